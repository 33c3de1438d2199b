"""Config loading: defaults, YAML inheritance, add/remove losses, dotted overrides and every error message."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from plgin_train.config import (
    Config,
    ConfigError,
    config_from_dict,
    config_to_dict,
    dump_config,
    load_config,
    save_config,
)

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data))
    return path


def test_defaults_without_file():
    cfg = load_config(None, check_registries=False)
    assert cfg == Config()
    assert cfg.train.lr == 1e-4 and cfg.data.frame_ids == [0, -1, 1] and cfg.train.max_steps == 0


def test_yaml_overrides_and_base_chain(tmp_path):
    write(tmp_path / "a.yaml", {"train": {"lr": 3e-4, "batch_size": 6}, "data": {"height": 64}})
    write(tmp_path / "b.yaml", {"base": "a.yaml", "train": {"batch_size": 2}})
    sub = tmp_path / "sub"
    sub.mkdir()
    write(sub / "c.yaml", {"base": "../b.yaml", "data": {"width": 96}})
    cfg = load_config(sub / "c.yaml", check_registries=False)
    # lr from a, batch size from b (overrides a), width from c, height from a; other keys default
    assert (cfg.train.lr, cfg.train.batch_size, cfg.data.height, cfg.data.width) == (3e-4, 2, 64, 96)
    assert cfg.train.epochs == 20


def test_add_and_remove_losses(tmp_path):
    write(tmp_path / "base.yaml", {"losses": [{"name": "a", "weight": 1.0}, {"name": "b", "weight": 2.0}]})
    write(tmp_path / "plus.yaml", {"base": "base.yaml", "add_losses": [{"name": "c", "weight": 0.5}]})
    write(tmp_path / "minus.yaml", {"base": "plus.yaml", "remove_losses": ["b"]})
    assert [e["name"] for e in load_config(tmp_path / "plus.yaml", check_registries=False).losses] == ["a", "b", "c"]
    assert [e["name"] for e in load_config(tmp_path / "minus.yaml", check_registries=False).losses] == ["a", "c"]
    write(tmp_path / "bad.yaml", {"base": "base.yaml", "remove_losses": ["zzz"]})
    with pytest.raises(ConfigError, match="remove_losses: no inherited loss named 'zzz'"):
        load_config(tmp_path / "bad.yaml", check_registries=False)


def test_cli_overrides_parse_yaml_scalars_and_lists():
    cfg = load_config(
        None,
        ["train.lr=2e-4", "train.batch_size=4", "losses.0.weight=0.5", "data.frame_ids=[0,-2,-1,1,2]", "data.png=true"],
        check_registries=False,
    )
    assert cfg.train.lr == pytest.approx(2e-4) and isinstance(cfg.train.lr, float)
    assert cfg.train.batch_size == 4 and cfg.data.png is True
    assert cfg.losses[0]["weight"] == 0.5 and cfg.data.frame_ids == [0, -2, -1, 1, 2]


@pytest.mark.parametrize(
    "override, message",
    [
        ("train.lr_rate=1", "unknown key 'train.lr_rate'; did you mean 'train.lr'?"),
        ("trian.lr=1", "unknown key 'trian'; did you mean 'train'?"),
        ("data.heigth=64", "unknown key 'data.heigth'; did you mean 'data.height'?"),
        ("train.batch_size=1.5", "'train.batch_size': expected int, got 1.5"),
        ("train.lr=fast", "'train.lr': expected float, got 'fast'"),
        ("data.png=3", r"'data.png': expected bool \(true/false\), got 3"),
        ("data.frame_ids=0", r"'data.frame_ids': expected list\[int\] \(a list\), got 0"),
        ("losses.7.weight=1", r"'losses.7': index 7 out of range \(the list has 2 items\)"),
        ("train.lr", "is not of the form dotted.key=value"),
    ],
)
def test_override_errors(override, message):
    with pytest.raises(ConfigError, match=message):
        load_config(None, [override], check_registries=False)


def test_unknown_key_in_yaml_names_dotted_path(tmp_path):
    write(tmp_path / "x.yaml", {"data": {"synthetic": {"drivez": 2}}})
    with pytest.raises(
        ConfigError, match=r"unknown key 'data.synthetic.drivez'; did you mean 'data.synthetic.drives'\?"
    ):
        load_config(tmp_path / "x.yaml", check_registries=False)


def test_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="config file not found: .*nope.yaml"):
        load_config(tmp_path / "nope.yaml")
    (tmp_path / "broken.yaml").write_text("train: [1, 2\n")
    with pytest.raises(ConfigError, match="cannot parse YAML .*broken.yaml"):
        load_config(tmp_path / "broken.yaml")
    write(tmp_path / "loop1.yaml", {"base": "loop2.yaml"})
    write(tmp_path / "loop2.yaml", {"base": "loop1.yaml"})
    with pytest.raises(ConfigError, match="circular 'base:' chain"):
        load_config(tmp_path / "loop1.yaml")


def test_registry_names_and_parameters_are_checked():
    with pytest.raises(
        ConfigError,
        match=r"losses.0.name: unknown loss 'wcll'; did you mean 'wcl'\? Registered losses: .*monodepth2_photometric",
    ):
        load_config(None, ["losses.0.name=wcll"])
    with pytest.raises(ConfigError, match=r"unknown key 'losses.0.ssim_wieght'; did you mean 'losses.0.ssim_weight'\?"):
        load_config(None, ["losses.0.ssim_wieght=0.5"])
    with pytest.raises(ConfigError, match=r"'losses.0.weight': expected float, got 'heavy'"):
        load_config(None, ["losses.0.weight=heavy"])
    with pytest.raises(
        ConfigError, match=r"model.depth.name: unknown network 'resnet_dpth'; did you mean 'resnet_depth'\?"
    ):
        load_config(None, ["model.depth.name=resnet_dpth"])
    with pytest.raises(
        ConfigError, match=r"unknown key 'model.depth.num_layer'; did you mean 'model.depth.num_layers'\?"
    ):
        load_config(None, ["model.depth.num_layer=18"])
    with pytest.raises(ConfigError, match=r"data.dataset: unknown dataset 'kitti'.*kitti_odom, kitti_raw"):
        load_config(None, ["data.dataset=kitti"])
    with pytest.raises(ConfigError, match=r"'train.device': expected one of 'auto', 'cpu', 'cuda', got 'tpu'"):
        load_config(None, ["train.device=tpu"])
    with pytest.raises(ConfigError, match=r"'data.scale_crop_draw': expected one of 'batch', 'sample', got 'epoch'"):
        load_config(None, ["data.scale_crop_draw=epoch"])
    with pytest.raises(
        ConfigError, match=r"'train.grad_clip_mode': expected one of 'global', 'per_parameter', got 'layer'"
    ):
        load_config(None, ["train.grad_clip_mode=layer"])
    with pytest.raises(ConfigError, match=r"'data.frame_ids': must start with 0"):
        load_config(None, ["data.frame_ids=[-1,0,1]"])


def test_resolved_config_round_trips(tmp_path):
    cfg = load_config(CONFIGS / "monodepth2_416x128.yaml", ["train.lr=3e-4"])
    save_config(cfg, tmp_path / "run" / "config.yaml")
    again = load_config(tmp_path / "run" / "config.yaml")
    assert again == cfg
    assert config_from_dict(config_to_dict(cfg)) == cfg
    assert "lr: 0.0003" in dump_config(cfg)


def test_network_entry_overrides_merge_into_the_default_entry_unless_renamed():
    """``model.depth.num_layers=50`` keeps the default ``name``/other keys; a new ``name`` starts afresh (its
    class's defaults), so resnet-only keys do not leak into a dispnet entry."""
    cfg = load_config(None, ["model.depth.num_layers=50"])
    assert cfg.model.depth == {"name": "resnet_depth", "num_layers": 50}
    cfg = load_config(None, ["model.depth={name: dispnet, batch_norm: true}"])
    assert cfg.model.depth == {"name": "dispnet", "batch_norm": True}


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("train.batch_size=0", r"'train\.batch_size': must be at least 1, got 0"),
        ("train.epochs=-1", r"'train\.epochs': must be at least 1, got -1"),
        ("data.height=0", r"'data\.height': must be at least 1, got 0"),
        ("output.keep_checkpoints=0", r"'output\.keep_checkpoints': must be at least 1"),
        ("train.max_nonfinite_steps=0", r"'train\.max_nonfinite_steps': must be at least 1"),
        ("train.max_steps=-5", r"'train\.max_steps': must be a finite number >= 0 .*got -5"),
        ("val.every=-1", r"'val\.every': must be a finite number >= 0"),
        ("train.grad_clip=.inf", r"'train\.grad_clip': must be a finite number >= 0 .*got inf"),
        ("train.lr=0", r"'train\.lr': must be a finite number > 0, got 0\.0"),
        ("train.lr=.nan", r"'train\.lr': must be a finite number > 0, got nan"),
        ("train.betas=[0.9, 1.0]", r"'train\.betas': must be two numbers in \[0, 1\)"),
        ("model.scales=[0, 0]", r"'model\.scales': must be distinct integers >= 0"),
    ],
)
def test_out_of_range_values_fail_at_load_time(override: str, message: str) -> None:
    """Sizes, counts, rates and steps are range-checked when the config is loaded (train.batch_size=0 used to
    end in a ZeroDivisionError inside the sampler)."""
    with pytest.raises(ConfigError, match=message):
        load_config(None, [override], check_registries=False)
    # the boundary values are accepted
    load_config(None, ["train.max_steps=0", "val.every=0", "train.batch_size=1"], check_registries=False)
