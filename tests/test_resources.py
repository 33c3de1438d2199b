"""Config-name and split lookup (``plgin_train.resources``) and the ``plgin-train TOOL`` dispatch."""

from __future__ import annotations

from pathlib import Path

import pytest

from plgin_train import cli
from plgin_train.config import ConfigError, config_file, load_config
from plgin_train.resources import CONFIGS_DIR, SPLITS_DIR, find_config

REPO = Path(__file__).resolve().parents[1]


def test_checkout_reads_the_repository_folders():
    assert CONFIGS_DIR == REPO / "configs" and SPLITS_DIR == REPO / "splits"


def test_bare_names_and_repository_paths(tmp_path, monkeypatch):
    """From any working directory: a bare name, a name with .yaml, a sub-folder name and a repository-style
    ``configs/...`` path all give the same file; a local file of that path wins."""
    monkeypatch.chdir(tmp_path)
    expected = REPO / "configs" / "monodepth2_wcl.yaml"
    for name in ("monodepth2_wcl", "monodepth2_wcl.yaml", "configs/monodepth2_wcl.yaml"):
        assert find_config(name) == expected
    assert find_config("ablation/wcl_lambda0.5") == REPO / "configs" / "ablation" / "wcl_lambda0.5.yaml"
    (tmp_path / "monodepth2_wcl.yaml").write_text("train: {lr: 0.5}\n")
    assert load_config("monodepth2_wcl.yaml", check_registries=False).train.lr == 0.5
    assert any(e["name"] == "wcl" for e in load_config("monodepth2_wcl", check_registries=False).losses)


def test_unknown_name_lists_the_configs():
    with pytest.raises(
        ConfigError, match=r"config file not found: monodepth3 \(not a file, nor a config name .*quickstart_wcl"
    ):
        config_file("monodepth3")


def test_tool_dispatch(capsys):
    """``plgin-train check ...`` runs the check tool (its usage error, status 2, names its program)."""
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["check"])
    assert exit_info.value.code == 2
    assert "plgin-train check: error: the following arguments are required: --data_path" in capsys.readouterr().err
    assert cli.main(["--config", "quickstart", "--print-config"]) == 0
    assert "split: data/synthetic_raw/splits" in capsys.readouterr().out
