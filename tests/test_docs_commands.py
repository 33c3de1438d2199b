"""Every command in the ```bash blocks of README.md and docs/*.md parses as written.

Nothing runs: ``plgin-train TOOL ...`` is parsed by that tool's own argparse parser (the tool's ``main`` is
called with ``ArgumentParser.parse_args`` replaced by one that parses and then stops), ``plgin-train --config
NAME overrides...`` resolves the config with its overrides (unknown keys and wrong types fail),
``plgin-train compare`` / ``reproduce`` also resolve each config with the overrides they pass on, and
``python scripts/NAME.py ...`` is parsed by the script's parser. Paths are only parsed, never opened, so
placeholders such as ``/data/kitti_raw`` or ``RUN_DIR`` are fine. Other commands (``pip``, ``bash``, ``ruff``,
``tensorboard``, ``python -m pytest``) are not checked.
"""

from __future__ import annotations

import argparse
import importlib
import re
import runpy
import shlex
import sys
from pathlib import Path

import pytest

from plgin_train import cli
from plgin_train.config import load_config

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def bash_commands(markdown: str) -> list[str]:
    """The commands of the ```bash blocks of a markdown text: ``\\`` continuations joined, comment lines and
    blank lines dropped, ``&&`` / ``;`` chains split."""
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", markdown, re.S):
        joined = re.sub(r"\s*\\\n\s*", " ", block)
        for line in joined.splitlines():
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            for part in re.split(r"\s(?:&&|;|\|\|)\s", line):
                if part.strip():
                    commands.append(part.strip())
    return commands


class _Parsed(Exception):
    def __init__(self, namespace: argparse.Namespace) -> None:
        super().__init__("parsed")
        self.namespace = namespace


def _parse_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every ArgumentParser stop with ``_Parsed`` right after it parsed its arguments."""
    original_parse, original_intermixed = (
        argparse.ArgumentParser.parse_args,
        argparse.ArgumentParser.parse_intermixed_args,
    )

    def parse_args(self, args=None, namespace=None):
        raise _Parsed(original_parse(self, args, namespace))

    def parse_intermixed_args(self, args=None, namespace=None):
        raise _Parsed(original_intermixed(self, args, namespace))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_args)
    monkeypatch.setattr(argparse.ArgumentParser, "parse_intermixed_args", parse_intermixed_args)


def _tool_module(tool: str) -> str:
    if tool in cli.TOOLS:
        return cli.TOOLS[tool][0]
    raise AssertionError(f"unknown tool '{tool}' (plgin-train tools: {', '.join(cli.TOOLS)})")


def _parse_with(call, argv: list[str], monkeypatch: pytest.MonkeyPatch) -> argparse.Namespace | None:
    """``call(argv)`` with parse-only parsers: the namespace, or None for ``--help``; a parse error fails."""
    with monkeypatch.context() as patch:
        _parse_only(patch)
        try:
            call(argv)
        except _Parsed as parsed:
            return parsed.namespace
        except SystemExit as stop:
            if stop.code in (0, None) and ("-h" in argv or "--help" in argv):
                return None
            raise AssertionError(f"arguments rejected (exit {stop.code}): {shlex.join(argv)}") from None
    raise AssertionError(f"no argument parser was reached for: {shlex.join(argv)}")


def _check_configs(configs: list[str], overrides: list[str]) -> None:
    """Each ``NAME[:key=value...]`` resolved with its own and the shared overrides."""
    for text in configs:
        name, *own = text.split(":")
        load_config(name, [*overrides, *own])


def check_plgin_train(argv: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """``plgin-train ARGV`` parsed (a tool) or resolved (a config), as described in the module docstring."""
    if argv and argv[0] in ("-h", "--help"):
        return
    if argv and not argv[0].startswith("-"):
        tool, rest = argv[0], argv[1:]
        module = importlib.import_module(_tool_module(tool))
        args = _parse_with(module.main, rest, monkeypatch)
        if args is None:
            return
        if tool == "compare":
            configs = [c for c in args.configs if not ("=" in c and ":" not in c.split("=", 1)[0])]
            shared = [c for c in args.configs if c not in configs] + list(args.overrides)
            _check_configs(configs, shared)
        elif tool == "reproduce" and args.rows:
            _check_configs([row.strip() for row in args.rows.split(",") if row.strip()], list(args.overrides))
        return
    args = _parse_with(lambda rest: cli.build_parser().parse_intermixed_args(rest), argv, monkeypatch)
    if args is not None:
        load_config(args.config, args.overrides)


def check_command(command: str, monkeypatch: pytest.MonkeyPatch) -> bool:
    """Check one shell command; False when it is not one this test checks."""
    argv = shlex.split(command, comments=True)
    while argv and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*=\S*", argv[0]):  # VAR=value prefixes
        argv = argv[1:]
    if not argv:
        return False
    if argv[0] == "plgin-train":
        check_plgin_train(argv[1:], monkeypatch)
        return True
    if argv[0] == "torchrun" and "-m" in argv and argv[argv.index("-m") + 1] == "plgin_train":
        check_plgin_train(argv[argv.index("-m") + 2 :], monkeypatch)
        return True
    if argv[0] in ("python", "python3") and argv[1:3] == ["-m", "plgin_train"]:
        check_plgin_train(argv[3:], monkeypatch)
        return True
    if argv[0] in ("python", "python3") and len(argv) > 1 and argv[1].startswith("scripts/"):
        script = REPO / argv[1]
        assert script.is_file(), f"{command}: no such script"

        def run_script(rest: list[str]) -> None:
            monkeypatch.setattr(sys, "argv", [str(script), *rest])
            runpy.run_path(str(script), run_name="__main__")

        _parse_with(run_script, argv[2:], monkeypatch)
        return True
    if argv[0] == "bash" and len(argv) > 1 and argv[1].startswith("scripts/"):
        assert (REPO / argv[1]).is_file(), f"{command}: no such script"
        return True
    return False


def _doc_commands() -> list[tuple[str, str]]:
    return [
        (path.relative_to(REPO).as_posix(), command) for path in DOCS for command in bash_commands(path.read_text())
    ]


def test_the_docs_have_commands() -> None:
    commands = _doc_commands()
    assert any(c.startswith("plgin-train --config") for _, c in commands), commands
    assert any(c.startswith("plgin-train evaluate_depth") for _, c in commands), commands


@pytest.mark.parametrize(
    "where,command", _doc_commands(), ids=lambda value: value[:80] if isinstance(value, str) else ""
)
def test_doc_command_parses(where: str, command: str, monkeypatch: pytest.MonkeyPatch) -> None:
    try:
        check_command(command, monkeypatch)
    except AssertionError:
        raise
    except Exception as error:  # a ConfigError from an override, a bad type...
        raise AssertionError(f"{where}: {command}\n-> {type(error).__name__}: {error}") from error


def test_the_extractor_and_checks_catch_a_bad_flag(monkeypatch: pytest.MonkeyPatch) -> None:
    text = (
        "Intro.\n\n```bash\n# a comment\nplgin-train evaluate_depth --data_path /data/kitti_raw --split eigen \\\n"
        "    --checkpoint RUN_DIR --no_such_flag\nplgin-train --config quickstart train.lr_rate=1e-4\n"
        "pip install -e .\n```\n\n```python\nplgin-train --bogus\n```\n"
    )
    commands = bash_commands(text)
    assert commands == [
        "plgin-train evaluate_depth --data_path /data/kitti_raw --split eigen --checkpoint RUN_DIR --no_such_flag",
        "plgin-train --config quickstart train.lr_rate=1e-4",
        "pip install -e .",
    ]
    with pytest.raises(AssertionError, match="rejected"):
        check_command(commands[0], monkeypatch)
    with pytest.raises(Exception, match="lr_rate"):
        check_command(commands[1], monkeypatch)
    assert check_command(commands[2], monkeypatch) is False
    # the same commands without the mistakes pass
    assert check_command(commands[0].removesuffix(" --no_such_flag"), monkeypatch)
    assert check_command("plgin-train --config quickstart train.lr=1e-4", monkeypatch)
    with pytest.raises(AssertionError, match="rejected"):
        check_command("plgin-train compare --configs quickstart --seeds 0,1 --no_such_flag", monkeypatch)
    with pytest.raises(Exception, match="lr_rate"):
        check_command("plgin-train compare --configs quickstart:train.lr_rate=1 --seeds 0,1", monkeypatch)
    with pytest.raises(Exception, match="lr_rate"):
        check_command("plgin-train reproduce --rows zhou,quickstart --synthetic train.lr_rate=1", monkeypatch)
