"""Trainer: exact resume, determinism, non-finite handling, checkpoints, DDP on CPU, CLI."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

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
    tie-break noise), because every random stream is either seeded per sample or saved in the checkpoint."""
    straight = Trainer(load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "a", "train.max_steps=10")), progress=False)
    straight.train()
    first = Trainer(load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "b", "train.max_steps=5")), progress=False)
    first.train()
    assert first.step == 5 and (tmp_path / "b" / "checkpoints" / "step_00000005.pt").is_file()
    resumed = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "b", "train.max_steps=10", "train.resume=auto")),
        progress=False,
    )
    resumed.train()
    assert resumed.step == 10
    torch.testing.assert_close(parameters(resumed), parameters(straight), rtol=1e-5, atol=1e-6)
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
    cfg = load_config(None, tiny_overrides(synthetic_raw_root, out, "train.max_steps=1", "eval.after_training=true",
                                           "output.tensorboard=true", "model.depth.min_depth=0.01",
                                           "model.depth.max_depth=10.0"))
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


def test_nonfinite_steps_are_skipped_then_stop_names_the_term(synthetic_raw_root, tmp_path):
    overrides = tiny_overrides(
        synthetic_raw_root, tmp_path / "nan", "train.max_steps=20", "train.max_nonfinite_steps=3",
        "losses=[{name: test_nan_after, start: 2}]",
    )
    trainer = Trainer(load_config(None, overrides), progress=False)
    with pytest.raises(NonFiniteLossError, match="3 consecutive non-finite steps at step 2.*test_nan_after/bad_term"):
        trainer.train()
    assert trainer.step == 2 and trainer.nonfinite_total == 3


def test_sampler_shards_and_resumes():
    """Two ranks see disjoint halves of one permutation; starting at batch k drops exactly k batches."""
    a = ResumableSampler(20, batch_size=3, seed=1, rank=0, world_size=2)
    b = ResumableSampler(20, batch_size=3, seed=1, rank=1, world_size=2)
    ia, ib = list(a), list(b)
    assert len(ia) == len(ib) == 9 and not set(ia) & set(ib)
    assert all(epoch == 0 for epoch, _ in ia)
    a.set_epoch(0, start_batch=2)
    assert list(a) == ia[6:]
    a.set_epoch(1)
    assert [i for _, i in a] != [i for _, i in ia] and all(epoch == 1 for epoch, _ in a)


def _ddp_worker(rank: int, world: int, port: int, overrides: list[str], out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE=str(world), RANK=str(rank), LOCAL_RANK=str(rank))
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
    argv = ["train.lr=3e-4", "--config", str(REPO / "configs" / "zhou.yaml"), "--no-progress", "train.max_steps=7",
            "--print-config", "losses.2.weight=0.05"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "lr: 0.0003" in printed and "max_steps: 7" in printed and "weight: 0.05" in printed


def test_help_explains_overrides():
    out = subprocess.run([sys.executable, "-m", "plgin_train", "--help"], capture_output=True, text=True, check=True).stdout
    assert "dotted.key=value" in out and "losses.0.weight=0.5" in out
