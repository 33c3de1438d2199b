"""docs/configs.md is generated from the typed config and the registries: it must match the code."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

from plgin_train.config import Config
from plgin_train.registry import LOSSES, NETWORKS

REPO = Path(__file__).resolve().parents[1]


def _generator():
    spec = importlib.util.spec_from_file_location("config_docs", REPO / "scripts" / "config_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _keys(cls: type, prefix: str = "") -> list[str]:
    keys = []
    instance = cls()
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        keys.append(key)
        value = getattr(instance, f.name)
        if dataclasses.is_dataclass(value):
            keys += _keys(type(value), key + ".")
    return keys


def test_configs_md_is_up_to_date() -> None:
    text = (REPO / "docs" / "configs.md").read_text()
    assert text == _generator().render(), "docs/configs.md is out of date: run python scripts/config_docs.py"


def test_every_config_key_and_registered_name_is_documented() -> None:
    text = (REPO / "docs" / "configs.md").read_text()
    missing = [key for key in _keys(Config) if f"| `{key}` |" not in text]
    assert not missing, f"keys missing from docs/configs.md: {missing}"
    names = [
        name
        for registry in (LOSSES, NETWORKS)
        for name in _generator().builtin_names(registry)
        if f"### `{name}`" not in text
    ]
    assert not names, f"registered names missing from docs/configs.md: {names}"


def test_args_section_parser() -> None:
    doc = (
        "Summary.\n\nArgs:\n    weight: the multiplier\n        of the term.\n    eps: regularisation.\n\n"
        "Returns:\n    x\n"
    )
    assert _generator()._args_section(doc) == {"weight": "the multiplier of the term.", "eps": "regularisation."}
