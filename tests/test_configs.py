"""Every shipped config under configs/: it loads, builds, runs one forward pass, and matches the paper's rows.

The smoke test trains each Table 1 baseline and its +WCL row (and one odometry row) for 2 steps on the tiny
synthetic KITTI-format fixtures.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from plgin_train.config import config_to_dict, load_config
from plgin_train.losses import build_loss
from plgin_train.losses.gordon import PoseCycleConsistency
from plgin_train.losses.wcl import WassersteinConsistencyLoss
from plgin_train.model import build_model
from plgin_train.schema import ALL_NEEDS, EXPLAINABILITY_MASK
from plgin_train.trainer import Trainer, to_device

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
ALL_CONFIGS = sorted(CONFIGS.rglob("*.yaml"))
HEIGHT, WIDTH = 64, 192

#: PLG-IN's lambda_w per baseline (section "Training" of the experiments).
#: The quickstart is monodepth2 on synthetic data, so its WCL row uses monodepth2's lambda.
PAPER_LAMBDA = {"zhou": 7.0, "vid2depth": 2.0, "gordon": 3.0, "monodepth2": 0.5, "quickstart": 0.5}
#: WCL's reduction over the sources per baseline: the baselines whose code sums its per-pair terms sum WCL too.
PAPER_REDUCTION = {"zhou": "sum", "vid2depth": "sum", "gordon": "sum", "monodepth2": "mean", "quickstart": "mean"}
#: "+ WCL" row -> the row it adds WCL to (vid2depth and Gordon et al. drop their own consistency loss first).
WCL_ROWS = {
    "quickstart_wcl": "quickstart",
    "quickstart_wcl_converged": "quickstart",
    "quickstart_wcl_mean_depth": "quickstart",
    "zhou_wcl": "zhou",
    "vid2depth_wcl": "vid2depth_noicp",
    "gordon_wcl": "gordon_nodc",
    "monodepth2_wcl": "monodepth2",
    "monodepth2_416x128_wcl": "monodepth2_416x128",
    "zhou_odom_wcl": "zhou_odom",
    "monodepth2_odom_wcl": "monodepth2_odom",
    "monodepth2_odom_416x128_wcl": "monodepth2_odom_416x128",
}


def config_name(path: Path) -> str:
    """``configs/ablation/wcl_nc16_nr4.yaml`` -> ``ablation/wcl_nc16_nr4``."""
    return path.relative_to(CONFIGS).with_suffix("").as_posix()


def fake_batch(frame_ids: list[int], batch_size: int = 1) -> dict:
    """Random images at scales 0..3 of a HEIGHT x WIDTH input and matching pinhole intrinsics."""
    generator = torch.Generator().manual_seed(0)
    batch = {}
    for s in range(4):
        height, width = HEIGHT // 2**s, WIDTH // 2**s
        K = torch.eye(4).repeat(batch_size, 1, 1)
        K[:, 0, 0], K[:, 1, 1] = 0.58 * width, 1.92 * height
        K[:, 0, 2], K[:, 1, 2] = (width - 1) / 2, (height - 1) / 2
        batch[("K", s)], batch[("inv_K", s)] = K, torch.linalg.inv(K)
        for f in frame_ids:
            image = torch.rand(batch_size, 3, height, width, generator=generator)
            batch[("color", f, s)] = batch[("color_aug", f, s)] = image
    return batch


def test_every_table_row_has_a_config():
    names = {config_name(p) for p in ALL_CONFIGS}
    table1 = {
        "zhou",
        "zhou_wcl",
        "vid2depth",
        "vid2depth_noicp",
        "vid2depth_wcl",
        "gordon",
        "gordon_nodc",
        "gordon_wcl",
        "monodepth2_416x128",
        "monodepth2_416x128_wcl",
        "monodepth2",
        "monodepth2_wcl",
    }
    table2 = {
        "zhou_odom",
        "zhou_odom_wcl",
        "monodepth2_odom_416x128",
        "monodepth2_odom_416x128_wcl",
        "monodepth2_odom",
        "monodepth2_odom_wcl",
    }
    table3 = {f"ablation/wcl_lambda{x}" for x in ("0.1", "0.3", "0.5", "0.7", "1.0", "2.0")}
    grids = ((64, 16), (32, 16), (64, 8), (32, 8), (16, 8), (32, 4), (16, 4))
    table3 |= {f"ablation/wcl_nc{c}_nr{r}" for c, r in grids}
    assert table1 | table2 | table3 <= names


@pytest.mark.parametrize("path", ALL_CONFIGS, ids=config_name)
def test_config_loads_builds_and_runs_forward(path: Path):
    """Load, build the model and the losses, check the losses' needs against the model, then one forward
    pass of model and losses on a random batch at 64x192 (finite terms)."""
    cfg = load_config(path)
    assert cfg.output.dir == f"runs/{config_name(path)}"
    model = build_model(cfg)
    losses = [build_loss(entry, f"losses.{i}", frame_ids=cfg.data.frame_ids) for i, entry in enumerate(cfg.losses)]
    needs = set().union(*(loss.needs for loss in losses))
    assert needs <= ALL_NEEDS
    if EXPLAINABILITY_MASK in needs:
        assert model.pose_net.has_explainability
    if any(isinstance(loss, PoseCycleConsistency) for loss in losses):
        # with 'invert' the backward motion is the exact inverse and the cycle terms are identically zero
        assert cfg.model.reverse_pose == "network"
    batch = fake_batch(cfg.data.frame_ids)
    with torch.no_grad():
        outputs = model(batch, needs)
        for entry, loss in zip(cfg.losses, losses):
            for key, value in loss(batch, outputs).items():
                if not key.startswith("_"):
                    assert torch.isfinite(value), f"{entry['name']}/{key} = {value}"


@pytest.mark.parametrize("path", ALL_CONFIGS, ids=config_name)
def test_wcl_weights_and_grids_follow_the_paper(path: Path):
    """lambda_w per baseline as in the paper; ablation files carry the lambda / grid their names state; every
    other WCL row uses the paper's grid (16, 4); all use eps 1e-3, 100 unrolled iterations, the finest depth,
    both pose directions from the pose network, and their baseline's reduction over the sources."""
    name = config_name(path)
    cfg = load_config(path)
    built = [build_loss(e, f"losses.{i}", frame_ids=cfg.data.frame_ids) for i, e in enumerate(cfg.losses)]
    found = [loss for loss in built if isinstance(loss, WassersteinConsistencyLoss)]
    if not found:
        assert "wcl" not in name
        return
    (loss,) = found
    baseline = "monodepth2" if name.startswith("ablation/") else name.split("_")[0]
    assert cfg.model.reverse_pose == "network"
    if name.endswith("_mean_depth"):
        # the scale-aware variant (beyond the paper): relative eps with sqrt(eps) = 1 % of the mean depth
        assert (loss.normalize, loss.eps, loss.weight, loss.reduction) == ("mean_depth", 1e-4, 0.5, "mean")
        return
    assert (loss.reduction, loss.normalize) == (PAPER_REDUCTION[baseline], "none")
    if name.endswith("_converged"):
        # the converged variant (annealed, envelope-gradient engine) differs from the paper on purpose
        assert loss.grad == "envelope" and loss.weight == 0.5
        return
    assert (loss.eps, loss.n_iters, loss.grad, tuple(loss.scales)) == (1e-3, 100, "unrolled", (0,))
    if name.startswith("ablation/"):
        lam = re.fullmatch(r"ablation/wcl_lambda([0-9.]+)", name)
        grid = re.fullmatch(r"ablation/wcl_nc(\d+)_nr(\d+)", name)
        expected = (float(lam.group(1)), 16, 4) if lam else (0.5, int(grid.group(1)), int(grid.group(2)))
        assert (loss.weight, loss.n_c, loss.n_r) == expected
        assert (cfg.data.height, cfg.data.width) == (128, 416)
        return
    assert (loss.weight, loss.n_c, loss.n_r) == (PAPER_LAMBDA[baseline], 16, 4)


@pytest.mark.parametrize("row, baseline", sorted(WCL_ROWS.items()))
def test_wcl_row_is_its_baseline_plus_one_loss(row: str, baseline: str):
    """Everything but the output folder, the appended WCL entry and the reverse pose (the WCL rows estimate both
    directions with the pose network) equals the baseline's resolved config."""
    with_wcl = config_to_dict(load_config(CONFIGS / f"{row}.yaml"))
    base = config_to_dict(load_config(CONFIGS / f"{baseline}.yaml"))
    assert with_wcl["losses"][:-1] == base["losses"] and with_wcl["losses"][-1]["name"] == "wcl"
    assert with_wcl["model"]["reverse_pose"] == "network"
    for tree in (with_wcl, base):
        del tree["losses"], tree["output"]["dir"], tree["model"]["reverse_pose"]
    assert with_wcl == base


def test_ablation_rows_differ_from_the_416x128_wcl_row_only_in_wcl():
    reference = config_to_dict(load_config(CONFIGS / "monodepth2_416x128_wcl.yaml"))
    reference_losses = reference.pop("losses")
    del reference["output"]["dir"]
    for path in sorted((CONFIGS / "ablation").glob("*.yaml")):
        tree = config_to_dict(load_config(path))
        assert tree.pop("losses")[:-1] == reference_losses[:-1], path.name
        del tree["output"]["dir"]
        assert tree == reference, path.name


SMOKE = [
    "zhou",
    "zhou_wcl",
    "vid2depth",
    "vid2depth_wcl",
    "gordon",
    "gordon_wcl",
    "monodepth2_416x128",
    "monodepth2_416x128_wcl",
    "zhou_odom_wcl",
]


def parameters(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().flatten().clone() for p in module.parameters()])


@pytest.mark.parametrize("name", SMOKE)
def test_two_training_steps_on_synthetic_data(name: str, request: pytest.FixtureRequest, tmp_path: Path):
    """Two optimiser steps through ``Trainer.train`` on the synthetic fixture: every loss term finite,
    every configured loss present, depth and pose weights changed."""
    fixture = "synthetic_odom_root" if "odom" in name else "synthetic_raw_root"
    root: Path = request.getfixturevalue(fixture)
    overrides = [
        f"data.path={root}",
        f"data.split={root / 'splits'}",
        "data.png=true",
        f"data.height={HEIGHT}",
        f"data.width={WIDTH}",
        "train.batch_size=2",
        "train.num_workers=0",
        "train.max_steps=2",
        "output.tensorboard=false",
        "output.image_every=0",
        "output.log_every=1000",
        "val.max_batches=1",
        f"output.dir={tmp_path}",
    ]
    trainer = Trainer(load_config(CONFIGS / f"{name}.yaml", overrides), progress=False)
    depth_before, pose_before = parameters(trainer.model.depth_net), parameters(trainer.model.pose_net)
    recorded: list[dict] = []
    compute = trainer.compute_losses

    def recording(batch: dict, outputs: dict):
        total, terms, aux = compute(batch, outputs)
        if trainer.model.training:  # the training steps, not the validation at the last step
            recorded.append({"total": total.detach(), **{k: v.detach() for k, v in terms.items()}})
        return total, terms, aux

    trainer.compute_losses = recording
    results = trainer.train()
    assert results["step"] == 2 and results["nonfinite_steps"] == 0
    assert len(recorded) == 2
    for step in recorded:
        assert all(torch.isfinite(v) for v in step.values()), step
        assert {key.split("/")[0] for key in step if key != "total"} == set(trainer.loss_names)
    assert not torch.equal(parameters(trainer.model.depth_net), depth_before)
    assert not torch.equal(parameters(trainer.model.pose_net), pose_before)
    if name.startswith("gordon"):
        # reverse_pose: network estimates T_{f->0} from the reversed pair, so the cycle is not trivially closed
        assert all(step["pose_cycle_consistency/rotation_cycle"] > 1e-12 for step in recorded), recorded


@pytest.mark.parametrize("name", ["zhou", "monodepth2_416x128"])
def test_a_few_steps_on_one_synthetic_batch_reduce_the_loss(name: str, synthetic_raw_root: Path, tmp_path: Path):
    """Eight optimiser steps on one fixed batch must lower that batch's total loss (a working gradient path
    from every loss term through the networks; not a convergence claim)."""
    overrides = [
        f"data.path={synthetic_raw_root}",
        f"data.split={synthetic_raw_root / 'splits'}",
        "data.png=true",
        f"data.height={HEIGHT}",
        f"data.width={WIDTH}",
        "train.batch_size=2",
        "train.num_workers=0",
        "output.tensorboard=false",
        f"output.dir={tmp_path}",
    ]
    trainer = Trainer(load_config(CONFIGS / f"{name}.yaml", overrides), progress=False)
    batch = to_device(next(iter(trainer.train_loader)), trainer.device)
    losses = [float(trainer.train_step(batch).loss) for _ in range(8)]
    assert losses[-1] < 0.9 * losses[0], losses
