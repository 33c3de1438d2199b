"""The package's imports run one way: no module reaches itself through its imports (read with ``ast``), optimal
transport uses nothing from the losses, and the config uses nothing but the registry and the schema.

What counts as an import of module ``A``: every ``import`` / ``from ... import`` statement anywhere in ``A``'s
file, at module level, inside functions and under ``if TYPE_CHECKING`` alike. A function-level import only
postpones the dependency to the first call (it is the usual way a circle is hidden, not removed), so it is an
edge like any other. ``from P import name`` is an edge to the module ``P.name`` when that is a module of the
package, else to ``P``; importing a module also runs the ``__init__`` of every package above it, so those are
edges too, except the packages that contain ``A`` (Python is already importing them when ``A`` runs). The one
dependency that is not an import statement is a registry's lookup by name (``plgin_train.registry``): it imports
the registered package when a name is looked up, never while a module is being imported.
"""

from __future__ import annotations

import ast
from pathlib import Path

import plgin_train

PACKAGE_DIR = Path(plgin_train.__file__).parent


def module_names(root: Path, package: str) -> dict[str, Path]:
    """Dotted module name -> file for every ``.py`` below ``root`` (a package's ``__init__`` as the package)."""
    names = {}
    for path in sorted(root.rglob("*.py")):
        parts = [package, *path.relative_to(root).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        names[".".join(parts)] = path
    return names


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module -> the modules of the package it imports (see the module docstring for what counts)."""
    modules = module_names(root, package)
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the importer's package, one level up per extra dot
                    anchor = name.split(".") if is_package else name.split(".")[:-1]
                    anchor = anchor[: len(anchor) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                for alias in node.names:
                    submodule = f"{base}.{alias.name}"
                    targets.add(submodule if submodule in modules else base)
        edges = set()
        for target in targets:
            if target not in modules:
                continue  # outside the package
            parts = target.split(".")
            for depth in range(2, len(parts) + 1):
                ancestor = ".".join(parts[:depth])
                # The importer's own packages are being imported already; everything else runs now.
                if ancestor in modules and not (name == ancestor or name.startswith(ancestor + ".")):
                    edges.add(ancestor)
        graph[name] = edges
    return graph


def find_circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One circle ``[a, b, ..., a]`` of the graph, or None (depth-first search, three colours)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: finished
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for target in sorted(graph.get(node, ())):
            if state.get(target) == 1:
                return path[path.index(target) :] + [target]
            if target not in state:
                circle = visit(target)
                if circle:
                    return circle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            circle = visit(node)
            if circle:
                return circle
    return None


def test_the_package_has_no_import_circle() -> None:
    graph = import_graph(PACKAGE_DIR, "plgin_train")
    assert {"plgin_train.trainer", "plgin_train.ot.sinkhorn", "plgin_train.config"} <= set(graph)
    # The walk sees what it must: the trainer imports the depth evaluation inside its methods only.
    assert "plgin_train.eval.depth" in graph["plgin_train.trainer"]
    circle = find_circle(graph)
    assert circle is None, "import circle: " + " -> ".join(circle)


def test_layers() -> None:
    graph = import_graph(PACKAGE_DIR, "plgin_train")
    ot_imports = {target for name, targets in graph.items() if name.startswith("plgin_train.ot") for target in targets}
    assert not {t for t in ot_imports if t.startswith("plgin_train.losses")}, ot_imports
    # The config sits above the leaves only: the registries, the batch schema and the packaged-file locations.
    assert not graph["plgin_train.resources"], graph["plgin_train.resources"]
    leaves = {"plgin_train.registry", "plgin_train.schema", "plgin_train.resources"}
    assert graph["plgin_train.config"] <= leaves, graph["plgin_train.config"]
    assert graph["plgin_train.losses.wcl"] >= {"plgin_train.ot"}
    # The experiments (reproduce, compare) sit above the trainer and the evaluators: no module outside them
    # imports them, and no evaluator imports the trainer.
    experiments = {name for name in graph if name.startswith("plgin_train.experiments")}
    assert {"plgin_train.experiments.reproduce", "plgin_train.experiments.compare"} <= experiments
    upward = {name: targets & experiments for name, targets in graph.items() if name not in experiments}
    assert not any(upward.values()), {name: targets for name, targets in upward.items() if targets}
    eval_to_trainer = [
        name
        for name, targets in graph.items()
        if name.startswith("plgin_train.eval") and "plgin_train.trainer" in targets
    ]
    assert not eval_to_trainer, eval_to_trainer


def test_the_walk_finds_a_circle_through_a_function_level_import(tmp_path: Path) -> None:
    """A two-module package whose circle closes inside a function, and a relative import: the graph must show
    ``a -> b -> a``; without the function-level import there is none."""
    root = tmp_path / "pkg"
    root.mkdir()
    (root / "__init__.py").write_text("")
    (root / "a.py").write_text("from . import b\n")
    (root / "b.py").write_text("def late():\n    from pkg.a import thing\n    return thing\n")
    graph = import_graph(root, "pkg")
    assert graph == {"pkg": set(), "pkg.a": {"pkg.b"}, "pkg.b": {"pkg.a"}}
    assert find_circle(graph) == ["pkg.a", "pkg.b", "pkg.a"]
    (root / "b.py").write_text("import os\n")
    assert find_circle(import_graph(root, "pkg")) is None
