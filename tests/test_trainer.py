"""Trainer: exact resume, determinism, non-finite handling, checkpoints, DDP on CPU, CLI."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from plgin_train.checkpoint import CheckpointError
from plgin_train.cli import main
from plgin_train.config import load_config
from plgin_train.losses import LOSSES, Loss
from plgin_train.trainer import NonFiniteLossError, ResumableSampler, Trainer

REPO = Path(__file__).resolve().parents[1]


@LOSSES.register("test_nan_after")
class NanAfterLoss(Loss):
    """Test-only loss: a finite mean disparity until step ``start``, NaN afterwards."""

    def __init__(self, *, weight: float = 1.0, start: int = 0):
        super().__init__()
        self.weight, self.start, self.calls = weight, start, 0

    def forward(self, batch, outputs):
        self.calls += 1
        value = outputs[("disp", 0, 0)].mean() * self.weight
        return {"bad_term": value * float("nan") if self.calls > self.start else value}


@LOSSES.register("test_nan_pose")
class NanPoseLoss(Loss):
    """Test-only loss, listed before the photometric loss: at its call ``at`` it puts a NaN in the translation of
    every predicted pose (what a diverging pose network produces) and adds no term of its own."""

    def __init__(self, *, weight: float = 1.0, at: int = 1):
        super().__init__()
        self.weight, self.at, self.calls = weight, at, 0

    def forward(self, batch, outputs):
        self.calls += 1
        if self.calls == self.at:
            for key in [k for k in outputs if isinstance(k, tuple) and k[0] == "T"]:
                pose = outputs[key].clone()
                pose[:, 0, 3] = float("nan")
                outputs[key] = pose
        return {}


@LOSSES.register("test_nan_grad")
class NanGradLoss(Loss):
    """Test-only loss ``sqrt(d - d.detach())`` of the disparity: its value is exactly 0 (finite) and its gradient
    1 / (2 sqrt(0)) = inf, which back-propagates into inf and NaN parameter gradients."""

    def __init__(self, *, weight: float = 1.0):
        super().__init__()
        self.weight = weight

    def forward(self, batch, outputs):
        disp = outputs[("disp", 0, 0)]
        return {"zero": torch.sqrt(disp - disp.detach()).mean() * self.weight}


def tiny_overrides(root: Path, out: Path, *extra: str) -> list[str]:
    return [
        f"data.path={root}",
        f"data.split={root / 'splits'}",
        "data.png=true",
        "data.height=64",
        "data.width=192",
        "train.batch_size=2",
        "train.num_workers=0",
        "train.epochs=50",
        "output.tensorboard=false",
        "output.log_every=1000",
        "output.image_every=0",
        "val.max_batches=1",
        f"output.dir={out}",
        *extra,
    ]


def parameters(trainer: Trainer) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in trainer.model.parameters()])


def test_resume_equals_straight_run(synthetic_raw_root, tmp_path):
    """2 x 5 steps with a resume in between equal 10 steps straight (same data order, augmentation and
    tie-break noise), because every random stream is either seeded per sample (the scale-crop per batch) or
    saved in the checkpoint. With the per-batch scale-crop and per-parameter clipping on, so both are covered."""
    extra = ("data.scale_crop=0.15", "train.grad_clip=1.0", "train.grad_clip_mode=per_parameter")
    straight = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "a", "train.max_steps=10", *extra)),
        progress=False,
    )
    straight.train()
    first = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "b", "train.max_steps=5", *extra)),
        progress=False,
    )
    first.train()
    assert first.step == 5 and (tmp_path / "b" / "checkpoints" / "step_00000005.pt").is_file()
    resumed = Trainer(
        load_config(
            None, tiny_overrides(synthetic_raw_root, tmp_path / "b", "train.max_steps=10", "train.resume=auto", *extra)
        ),
        progress=False,
    )
    resumed.train()
    assert resumed.step == 10
    torch.testing.assert_close(parameters(resumed), parameters(straight), rtol=1e-5, atol=1e-6)
    # every checkpoint opens without unpickling objects
    # (steps 5 and 10 by the two runs, 8 at the end of the first epoch of 8 batches)
    steps = [
        torch.load(p, map_location="cpu", weights_only=True)["step"]
        for p in sorted((tmp_path / "b" / "checkpoints").glob("step_*.pt"))
    ]
    assert steps == [5, 8, 10]
    # and the run actually moved the weights (the comparison is not between two untouched models)
    assert not torch.allclose(parameters(first), parameters(straight))
    assert (tmp_path / "b" / "config.yaml").is_file()


def test_test_evaluation_records_scale_statistics(synthetic_raw_root, tmp_path):
    """After one step with ``eval.after_training`` metrics.json and TensorBoard hold the median scale, its
    spread and the fractions of pixels at the depth bounds; the fractions equal a count on the network's own
    depth (``disp_to_depth`` of its sigmoid) of the test images: depth <= 1.01 min_depth, >= 0.99 max_depth."""
    import json

    import numpy as np
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from plgin_train.data.build import build_dataset

    out = tmp_path / "run"
    cfg = load_config(
        None,
        tiny_overrides(
            synthetic_raw_root,
            out,
            "train.max_steps=1",
            "eval.after_training=true",
            "output.tensorboard=true",
            "model.depth.min_depth=0.01",
            "model.depth.max_depth=10.0",
        ),
    )
    trainer = Trainer(cfg, progress=False)
    trainer.train()
    test = json.loads((out / "metrics.json").read_text())["test"]
    assert test["median_scale"] > 0 and test["scale_std"] >= 0
    dataset = build_dataset(cfg.data, "test", is_train=False, frame_ids=[0], scales=[0])
    images = torch.stack([dataset[i][("color", 0, 0)] for i in range(len(dataset))])
    with torch.no_grad():
        depth = trainer.model.eval().depth_net.disp_to_depth(trainer.model.predict_depth(images)[0]).double().numpy()
    assert test["at_min_depth"] == pytest.approx(float(np.mean(depth <= 0.0101)), abs=1e-6)
    assert test["at_max_depth"] == pytest.approx(float(np.mean(depth >= 9.9)), abs=1e-6)
    events = EventAccumulator(str(out))
    events.Reload()
    for key in ("median_scale", "scale_std", "at_min_depth", "at_max_depth"):
        (scalar,) = events.Scalars(f"test/{key}")
        assert (scalar.step, scalar.value) == (1, pytest.approx(test[key], rel=1e-6, abs=1e-7))


def test_depths_on_a_bound_are_logged_and_a_saturated_map_warns_once(synthetic_raw_root, tmp_path, capsys):
    """monodepth2's default range [0.1, 100], tolerance 1 %: depths <= 0.101 are at min_depth, >= 99 at max_depth.
    A map with 1 of 4 pixels at each bound logs 25 % / 25 % and no warning; a map with 99 of 100 at max_depth
    (and one at 50) warns once, naming the bound, and not again at the next log step."""
    trainer = Trainer(load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "run")), progress=False)
    mixed = torch.tensor([0.1005, 99.5, 50.0, 1.0]).reshape(1, 1, 2, 2)
    assert trainer._depth_at_bounds({("depth", 0, 0): mixed}) == {"at_min_depth": 0.25, "at_max_depth": 0.25}
    assert "warning" not in capsys.readouterr().out
    saturated = torch.full((1, 1, 10, 10), 99.9)
    saturated[0, 0, 0, 0] = 50.0
    fractions = trainer._depth_at_bounds({("depth", 0, 0): saturated})
    assert fractions == {"at_min_depth": 0.0, "at_max_depth": pytest.approx(0.99)}
    printed = capsys.readouterr().out
    assert "99.0% of the predicted depths are at max_depth (100)" in printed and "train.seed" in printed
    trainer._depth_at_bounds({("depth", 0, 0): saturated})
    assert "warning" not in capsys.readouterr().out
    assert trainer._depth_at_bounds({}) == {}


def test_nonfinite_steps_are_skipped_then_stop_names_the_term(synthetic_raw_root, tmp_path):
    overrides = tiny_overrides(
        synthetic_raw_root,
        tmp_path / "nan",
        "train.max_steps=20",
        "train.max_nonfinite_steps=3",
        "losses=[{name: test_nan_after, start: 2}]",
    )
    trainer = Trainer(load_config(None, overrides), progress=False)
    with pytest.raises(NonFiniteLossError, match="3 consecutive non-finite steps at step 2.*test_nan_after/bad_term"):
        trainer.train()
    assert trainer.step == 2 and trainer.nonfinite_total == 3


def test_resume_auto_falls_back_past_a_corrupt_checkpoint(synthetic_raw_root, tmp_path, capsys):
    """Checkpoints at steps 1 and 2, then step 2 truncated (a damaged file) and a stale step_3 temporary (a kill
    mid-write): resume=auto says so, resumes from step 1 and deletes the temporary; resume=FILE on the damaged
    file is an error naming it, reported by the CLI as one line with exit status 1."""
    out = tmp_path / "run"
    first = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, out, "train.max_steps=2", "output.checkpoint_every=1")),
        progress=False,
    )
    first.train()
    checkpoints = out / "checkpoints"
    newest = checkpoints / "step_00000002.pt"
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(newest.read_bytes()[:1000])
    newest.write_bytes(damaged.read_bytes())
    stale = checkpoints / "step_00000003.pt.tmp"
    stale.write_bytes(b"half of a checkpoint")
    capsys.readouterr()
    resumed = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, out, "train.max_steps=3", "train.resume=auto")),
        progress=False,
    )
    resumed.train()
    printed = capsys.readouterr().out
    assert f"removed {stale}" in printed and not stale.exists()
    assert f"{newest} is not a plgin-train checkpoint: not a readable torch.save file" in printed
    assert "trying the previous checkpoint" in printed
    assert f"resumed from {checkpoints / 'step_00000001.pt'} at step 1" in printed
    assert resumed.step == 3

    with pytest.raises(CheckpointError, match=f"{damaged} is not a plgin-train checkpoint"):
        Trainer(
            load_config(None, tiny_overrides(synthetic_raw_root, out, f"train.resume={damaged}")), progress=False
        ).train()
    config = tmp_path / "tiny.yaml"
    config.write_text("{}\n")
    status = main(
        ["--config", str(config), "--no-progress", *tiny_overrides(synthetic_raw_root, out, f"train.resume={damaged}")]
    )
    err = capsys.readouterr().err
    assert status == 1 and err.startswith(f"error: {damaged} is not a plgin-train checkpoint") and err.count("\n") == 1


def test_nan_pose_is_a_skipped_step_not_a_crash(synthetic_raw_root, tmp_path):
    """A NaN pose translation for one step, on the CPU with the photometric loss's border padding, used to
    end the process with a segmentation fault in backward; now that step is skipped, reported naming the warp
    input, counted, and training goes on (in a subprocess, so that a crash fails this test, not the session)."""
    overrides = tiny_overrides(
        synthetic_raw_root,
        tmp_path / "nan_pose",
        "train.max_steps=4",
        "train.max_nonfinite_steps=2",
        "losses=[{name: test_nan_pose, at: 2}, {name: monodepth2_photometric}]",
    )
    code = (
        "import json, sys\n"
        "import tests.test_trainer\n"
        "from plgin_train.config import load_config\n"
        "from plgin_train.trainer import Trainer\n"
        "result = Trainer(load_config(None, json.loads(sys.argv[1])), progress=False).train()\n"
        "print('RESULT', json.dumps({'step': result['step'], 'nonfinite': result['nonfinite_steps']}))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code, json.dumps(overrides)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"},
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert (
        "step 1: monodepth2_photometric: warp_image: NaN in the sampling grid, from non-finite T_target_to_source"
        in run.stdout
    )
    assert "step skipped (1 in a row, 1 in total)" in run.stdout
    result = json.loads(run.stdout.split("RESULT", 1)[1])
    assert result == {"step": 4, "nonfinite": 1}


def test_nan_gradient_with_finite_loss_names_the_parameters(synthetic_raw_root, tmp_path):
    overrides = tiny_overrides(
        synthetic_raw_root,
        tmp_path / "nan_grad",
        "train.max_steps=3",
        "train.max_nonfinite_steps=1",
        "losses=[{name: test_nan_grad}]",
    )
    trainer = Trainer(load_config(None, overrides), progress=False)
    # Every parameter the loss reaches (the depth network's, less the unused coarse-scale heads) has a bad gradient.
    expected = (
        r"1 consecutive non-finite steps at step 0; the last: non-finite gradients with a finite loss in (\d+) of "
        r"\1 parameters \(depth_net\.encoder\.conv1\.weight, "
    )
    with pytest.raises(NonFiniteLossError, match=expected):
        trainer.train()


def test_train_compile_compiles_both_networks_in_place(synthetic_raw_root, tmp_path, monkeypatch):
    """``train.compile=true`` calls ``nn.Module.compile`` on the depth and the pose network (in place, so the
    checkpoint keys stay the eager ones) with dynamo's eager fallback on; the default compiles nothing. The real
    compilation is not run here (minutes on this CPU): ``Module.compile`` is recorded instead."""
    import torch._dynamo

    compiled = []
    monkeypatch.setattr(torch.nn.Module, "compile", lambda self, *a, **k: compiled.append(type(self).__name__))
    monkeypatch.setattr(torch._dynamo.config, "suppress_errors", False)
    Trainer(load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "eager")), progress=False)
    assert compiled == [] and torch._dynamo.config.suppress_errors is False
    trainer = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "compiled", "train.compile=true")),
        progress=False,
    )
    assert compiled == [type(trainer.model.depth_net).__name__, type(trainer.model.pose_net).__name__]
    assert torch._dynamo.config.suppress_errors is True
    assert all(not key.startswith("_orig_mod") for key in trainer.model.state_dict())


def test_sampler_shards_and_resumes():
    """Two ranks see disjoint halves of one permutation; starting at batch k drops exactly k batches and keeps
    the batch numbers; rank r's b-th batch is number 2 b + r."""
    a = ResumableSampler(20, batch_size=3, seed=1, rank=0, world_size=2)
    b = ResumableSampler(20, batch_size=3, seed=1, rank=1, world_size=2)
    ia, ib = list(a), list(b)
    assert len(ia) == len(ib) == 9 and not {i for _, i, _ in ia} & {i for _, i, _ in ib}
    assert all(epoch == 0 for epoch, _, _ in ia)
    assert [n for _, _, n in ia] == [0] * 3 + [2] * 3 + [4] * 3 and [n for _, _, n in ib] == [1] * 3 + [3] * 3 + [5] * 3
    a.set_epoch(0, start_batch=2)
    assert list(a) == ia[6:]
    a.set_epoch(1)
    assert [i for _, i, _ in a] != [i for _, i, _ in ia] and all(epoch == 1 for epoch, _, _ in a)


class _CropRecorder(torch.utils.data.Dataset):
    """The interface SeededAugmentation uses (``scale_crop``, ``sample_augmentation``, ``load_item``); an item
    is the augmentation it was loaded with, plus a flip drawn per item from the global RNG."""

    scale_crop = 0.15

    def __len__(self) -> int:
        return 12

    def sample_augmentation(self):
        from plgin_train.data import augment

        return augment.sample_augmentation(64, 192, flip=True, color_jitter=False, scale_crop=self.scale_crop)

    def load_item(self, index, augmentation):
        return {"index": index, "augmentation": augmentation}

    def __getitem__(self, index):
        return self.load_item(index, self.sample_augmentation())


@pytest.mark.parametrize("per_batch", [True, False])
def test_scale_crop_is_drawn_once_per_batch(per_batch: bool):
    """data.scale_crop_draw batch: every item of a batch (keys of one batch number) has the same scale-crop, the
    4 batches of an epoch draw 4 different ones, and reading the same keys again (a resumed run, another worker)
    gives the same crops; the flips stay per item. sample: the 4 items of a batch get 4 different crops."""
    from plgin_train.trainer import SeededAugmentation

    data = SeededAugmentation(_CropRecorder(), seed=3, crop_per_batch=per_batch)
    sampler = ResumableSampler(12, batch_size=3, seed=3)
    keys = list(sampler)
    items = [data[key] for key in keys]
    crops = [[items[3 * b + j]["augmentation"].scale_crop for j in range(3)] for b in range(4)]
    if per_batch:
        assert all(len(set(batch)) == 1 for batch in crops)
        assert len({batch[0] for batch in crops}) == 4
    else:
        assert all(len(set(batch)) == 3 for batch in crops)
    assert len({item["augmentation"].flip for item in items}) == 2
    assert [data[key]["augmentation"] for key in keys] == [item["augmentation"] for item in items]
    sampler.set_epoch(0, start_batch=2)
    assert [data[key]["augmentation"] for key in sampler] == [item["augmentation"] for item in items[6:]]


def _ddp_worker(rank: int, world: int, port: int, overrides: list[str], out: str) -> None:
    os.environ.update(
        MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(world), RANK=str(rank), LOCAL_RANK=str(rank)
    )
    torch.set_num_threads(1)
    trainer = Trainer(load_config(None, overrides), progress=False)
    trainer.train()
    torch.save(parameters(trainer), Path(out) / f"rank{rank}.pt")


def test_ddp_two_cpu_processes_keep_parameters_identical(synthetic_raw_root, tmp_path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    overrides = tiny_overrides(synthetic_raw_root, tmp_path / "ddp", "train.max_steps=3")
    mp.spawn(_ddp_worker, args=(2, port, overrides, str(tmp_path)), nprocs=2, join=True)
    p0, p1 = torch.load(tmp_path / "rank0.pt"), torch.load(tmp_path / "rank1.pt")
    torch.testing.assert_close(p0, p1, rtol=0, atol=1e-6)
    # rank 0 alone writes checkpoints
    assert (tmp_path / "ddp" / "checkpoints" / "step_00000003.pt").is_file()


def test_cli_print_config_and_errors(capsys):
    assert main(["--config", str(REPO / "configs" / "monodepth2_wcl.yaml"), "--print-config", "train.lr=3e-4"]) == 0
    printed = capsys.readouterr().out
    assert "lr: 0.0003" in printed and "name: wcl" in printed
    assert main(["--config", str(REPO / "configs" / "monodepth2.yaml"), "train.lr_rate=1"]) == 2
    assert "did you mean 'train.lr'?" in capsys.readouterr().err


def test_cli_overrides_may_follow_flags(capsys):
    """``--config X --no-progress a=1 b=2``: overrides before and after the flags are all applied."""
    argv = [
        "train.lr=3e-4",
        "--config",
        str(REPO / "configs" / "zhou.yaml"),
        "--no-progress",
        "train.max_steps=7",
        "--print-config",
        "losses.2.weight=0.05",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "lr: 0.0003" in printed and "max_steps: 7" in printed and "weight: 0.05" in printed


def test_help_explains_overrides():
    out = subprocess.run(
        [sys.executable, "-m", "plgin_train", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "dotted.key=value" in out and "losses.0.weight=0.5" in out


@pytest.mark.parametrize("draw", ["batch", "sample"])
def test_trainer_loader_shares_the_scale_crop_within_a_batch(synthetic_raw_root, tmp_path, draw: str):
    """Through the trainer's loader (the real KITTI dataset): the synthetic drives share one calibration, so the
    scale-crop alone sets each sample's K. data.scale_crop_draw batch: one K in the batch; sample: one per
    sample."""
    overrides = tiny_overrides(
        synthetic_raw_root,
        tmp_path / draw,
        "train.batch_size=3",
        "data.scale_crop=0.15",
        "data.flip=false",
        "data.color_jitter=false",
        f"data.scale_crop_draw={draw}",
    )
    trainer = Trainer(load_config(None, overrides), progress=False)
    K = next(iter(trainer.train_loader))[("K", 0)]
    distinct = {tuple(k.flatten().tolist()) for k in K}
    assert len(distinct) == (1 if draw == "batch" else 3)


@pytest.mark.parametrize("mode", ["global", "per_parameter"])
def test_clip_gradients_by_hand(mode: str):
    """Gradients (12, 16) (norm 20) and (3, 4) (norm 5); global norm sqrt(425) either way. per_parameter (slim's
    clip_by_norm per variable) at 10: the first becomes (6, 8), the second stays; global at 10: both times
    10 / (sqrt(425) + 1e-6) (torch's rule)."""
    from plgin_train.trainer import clip_gradients

    a = torch.nn.Parameter(torch.zeros(2, dtype=torch.float64))
    b = torch.nn.Parameter(torch.zeros(2, dtype=torch.float64))
    unused = torch.nn.Parameter(torch.zeros(1))
    a.grad = torch.tensor([12.0, 16.0], dtype=torch.float64)
    b.grad = torch.tensor([3.0, 4.0], dtype=torch.float64)
    norm = clip_gradients(iter([a, b, unused]), 10.0, mode)
    assert norm.item() == pytest.approx(425**0.5, rel=1e-12)
    if mode == "per_parameter":
        torch.testing.assert_close(a.grad, torch.tensor([6.0, 8.0], dtype=torch.float64), rtol=1e-12, atol=0)
        torch.testing.assert_close(b.grad, torch.tensor([3.0, 4.0], dtype=torch.float64), rtol=0, atol=0)
    else:
        factor = 10.0 / (425**0.5 + 1e-6)
        torch.testing.assert_close(a.grad, torch.tensor([12.0, 16.0], dtype=torch.float64) * factor)
        torch.testing.assert_close(b.grad, torch.tensor([3.0, 4.0], dtype=torch.float64) * factor)
    a.grad = torch.tensor([12.0, 16.0], dtype=torch.float64)
    clip_gradients(iter([a]), float("inf"), mode)
    torch.testing.assert_close(a.grad, torch.tensor([12.0, 16.0], dtype=torch.float64), rtol=0, atol=0)


def test_progress_bar_counts_steps_against_max_steps(synthetic_raw_root, tmp_path, monkeypatch):
    """A run that train.max_steps ends before its epochs shows one bar over the steps (total max_steps); a run
    that its epochs end shows one bar per epoch over its batches ("epoch 1/1", 8 batches of 2 of 16 samples)."""
    import plgin_train.trainer as trainer_module

    bars: list[dict] = []

    class RecordingBar(trainer_module.tqdm):
        def __init__(self, *args, **kwargs):
            bars.append(kwargs)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(trainer_module, "tqdm", RecordingBar)
    trainer = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "a", "train.max_steps=2")), progress=False
    )
    assert trainer.bounded_by_max_steps()
    trainer.train()
    assert [(b["total"], b["initial"], b["desc"], b["unit"]) for b in bars] == [(2, 0, "steps (epoch 1)", "step")]
    by_epochs = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "b", "train.epochs=1", "train.max_steps=100")),
        progress=False,
    )
    assert not by_epochs.bounded_by_max_steps()
    bar = by_epochs.progress_bar(by_epochs.total_steps())
    assert (bar.total, bar.n) == (by_epochs.sampler.batches_per_epoch(), 0) and bars[-1]["desc"] == "epoch 1/1"
    bar.close()


def test_optimizer_and_scheduler_come_from_overridable_builders(synthetic_raw_root, tmp_path):
    """The default builders make Adam and StepLR from the config; a subclass's builders replace them."""
    overrides = tiny_overrides(synthetic_raw_root, tmp_path / "run", "train.lr=3e-4", "train.scheduler_step=7")
    default = Trainer(load_config(None, overrides), progress=False)
    assert isinstance(default.optimizer, torch.optim.Adam) and default.optimizer.param_groups[0]["lr"] == 3e-4
    assert isinstance(default.scheduler, torch.optim.lr_scheduler.StepLR) and default.scheduler.step_size == 7

    class SGDTrainer(Trainer):
        def build_optimizer(self, parameters):
            return torch.optim.SGD(parameters, lr=self.cfg.train.lr, momentum=0.9)

        def build_scheduler(self, optimizer):
            return torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=0.5)

    custom = SGDTrainer(load_config(None, overrides), progress=False)
    assert isinstance(custom.optimizer, torch.optim.SGD) and custom.optimizer.param_groups[0]["momentum"] == 0.9
    assert isinstance(custom.scheduler, torch.optim.lr_scheduler.ExponentialLR)
    step = custom.train_step(next(iter(custom.train_loader)))
    assert step.applied and step.problem == "" and torch.isfinite(step.loss)
    assert step.terms and all(key.count("/") == 1 for key in step.terms) and ("depth", 0, 0) in step.outputs
