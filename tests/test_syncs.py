"""Host syncs of a training step, checked on the CPU: calls that would wait for an accelerator are counted.

A read of a tensor's value on the host (``bool``, ``float``, ``int``, ``.item()``, ``.tolist()``, ``.cpu()``,
``.numpy()``) blocks until the device has computed it, and ``torch.tensor(values, device=...)`` is a blocking
host-to-device copy. The tests patch those entry points and count the calls made from this project's code
(``plgin_train.*`` frames; PyTorch's own internals are not counted) during one training step.

Documented exceptions, reads of tensors that live on the CPU whatever the training device (no device sync):
``DOCUMENTED_CPU_READS`` (WCL's grid offsets, drawn from torch's global CPU generator so that a seeded run
reproduces them).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
import torch

import plgin_train.geometry.camera as camera
import plgin_train.ot.online as online
from plgin_train.config import load_config
from plgin_train.data import augment
from plgin_train.geometry.pose import make_transform
from plgin_train.losses import LOSSES, Loss
from plgin_train.ot.sinkhorn import CHECK_EVERY, sinkhorn_cost
from plgin_train.trainer import Trainer, unused_parameters
from tests.ot.test_sinkhorn_backends import road_like_clouds
from tests.test_trainer import tiny_overrides

#: Functions that read CPU tensors only (see the module docstring).
DOCUMENTED_CPU_READS = {"draw_grid_offsets"}
READS = ("__bool__", "__float__", "__int__", "__index__", "item", "tolist", "cpu", "numpy")


@contextmanager
def host_reads() -> Iterator[list[str]]:
    """Record ``"<read> <module>:<line>"`` for every host read of a tensor (and every ``torch.tensor`` call)
    made directly from a ``plgin_train`` module while the context is open."""
    calls: list[str] = []

    def counted(name: str, original):
        def wrapper(*args, **kwargs):
            frame = sys._getframe(1)
            module = frame.f_globals.get("__name__", "")
            if module.startswith("plgin_train") and frame.f_code.co_name not in DOCUMENTED_CPU_READS:
                calls.append(f"{name} {module}:{frame.f_lineno}")
            return original(*args, **kwargs)

        return wrapper

    saved = {name: getattr(torch.Tensor, name) for name in READS}
    tensor = torch.tensor
    try:
        for name, original in saved.items():
            setattr(torch.Tensor, name, counted(name, original))
        torch.tensor = counted("torch.tensor", tensor)
        yield calls
    finally:
        for name, original in saved.items():
            setattr(torch.Tensor, name, original)
        torch.tensor = tensor


@LOSSES.register("test_finest_disparity")
class FinestDisparity(Loss):
    """Test-only loss: the mean finest disparity (the decoder's coarser heads get no gradient)."""

    def forward(self, batch, outputs):
        return {"mean": outputs[("disp", 0, 0)].mean()}


def _accelerator_mode(monkeypatch) -> None:
    """The code paths taken off the CPU: ``warp_image`` flags NaN grids on the device, and the colour jitter of
    the network inputs runs batched."""
    check = camera.check_grid
    monkeypatch.setattr(
        camera, "check_grid", lambda grid, where, inputs, raise_error=None: check(grid, where, inputs, False)
    )
    jitter = augment.jitter_color_aug
    monkeypatch.setattr(augment, "jitter_color_aug", lambda *args, batched=None: jitter(*args, batched=True))


@pytest.mark.parametrize(
    "losses",
    [
        "[{name: monodepth2_photometric}, {name: edge_aware_smoothness, weight: 0.001}]",
        "[{name: monodepth2_photometric}, {name: wcl, weight: 0.5}]",
    ],
    ids=["monodepth2", "monodepth2_wcl"],
)
def test_a_training_step_reads_the_host_once(synthetic_raw_root, tmp_path, monkeypatch, losses):
    """In the accelerator code paths, one monodepth2 step (colour jitter of the inputs included; with and without
    WCL, the paper's fixed 100 Sinkhorn iterations) reads exactly one value on the host, the skip decision in
    ``train_step``, and makes no host-to-device copy; the step did update the weights (and jittered inputs)."""
    _accelerator_mode(monkeypatch)
    overrides = tiny_overrides(synthetic_raw_root, tmp_path / "run", "model.reverse_pose=network", f"losses={losses}")
    trainer = Trainer(load_config(None, overrides), progress=False)
    batch = next(iter(trainer.train_loader))
    before = [p.detach().clone() for p in trainer.model.parameters()]
    assert augment.JITTER_FACTORS in batch and bool(batch[augment.JITTER_APPLIED].any())
    with host_reads() as calls:
        step = trainer.train_step(batch)
    assert step.applied and ("color_aug", 0, 0) in batch
    assert len(calls) == 1 and calls[0].startswith("__bool__ plgin_train.trainer:"), calls
    assert any(not torch.equal(a, b) for a, b in zip(before, trainer.model.parameters()))


def test_a_nan_grid_off_the_cpu_gives_a_nan_warp_without_a_host_read():
    """In flag mode a NaN in one sample's pose makes that sample's warp NaN (so the loss is non-finite and the
    step is skipped) and leaves the other sample's warp as in raising mode; nothing is read on the host."""
    source = torch.rand(2, 3, 6, 8)
    depth = torch.full((2, 1, 6, 8), 2.0)
    K = torch.tensor([[4.0, 0, 3.5, 0], [0, 4, 2.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]).expand(2, 4, 4).clone()
    T = torch.eye(4).expand(2, 4, 4).clone()
    T[0, 0, 3] = 0.1
    reference, _ = camera.warp_image(source, depth, T, K, torch.linalg.inv(K))
    T[1, 0, 3] = float("nan")
    with host_reads() as calls:
        warped, _ = camera.warp_image(source, depth, T, K, torch.linalg.inv(K), check_nan=False)
    assert calls == []
    assert torch.isnan(warped[1]).all()
    torch.testing.assert_close(warped[0], reference[0], rtol=0, atol=0)
    with pytest.raises(camera.NonFiniteGridError, match="from non-finite T_target_to_source"):
        camera.warp_image(source, depth, T, K, torch.linalg.inv(K))


def test_make_transform_builds_its_last_row_on_the_device():
    R, t = torch.eye(3).expand(2, 3, 3), torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    with host_reads() as calls:
        T = make_transform(R, t)
    assert calls == []
    expected = torch.tensor([[1.0, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]])
    torch.testing.assert_close(T[0], expected, rtol=0, atol=0)


def test_online_sinkhorn_reads_the_host_once_per_window_and_redoes_a_bad_window(monkeypatch):
    """The online backend's warm-start checks are read once per CHECK_EVERY iterations (plus once for the final
    moments' shift) instead of every half-iteration, and the value still equals the unrolled one; when a
    deferred check fails, the window is recomputed with exact maxima and the value is unchanged."""
    x, y = road_like_clouds(2, 37, seed=0, extra=4)
    expected = sinkhorn_cost(x, y, 1e-3, 30, backend="unrolled")
    with host_reads() as calls:
        value = sinkhorn_cost(x, y, 1e-3, 30, backend="online", fuse=False, truncate=False)
    assert len(calls) <= 30 // CHECK_EVERY + 1, calls
    torch.testing.assert_close(value, expected, rtol=1e-10, atol=0.0)

    real = online.sums_in_range
    failures = {"left": 1}

    def failing_once(total):
        inside = real(total)
        if failures["left"]:
            failures["left"] -= 1
            return torch.zeros_like(inside)
        return inside

    monkeypatch.setattr(online, "sums_in_range", failing_once)
    redone = sinkhorn_cost(x, y, 1e-3, 30, backend="online", fuse=False, truncate=False)
    assert failures["left"] == 0
    torch.testing.assert_close(redone, expected, rtol=1e-10, atol=0.0)


def test_unused_parameters_are_found_by_a_dry_step(synthetic_raw_root, tmp_path):
    """DDP's find_unused_parameters is needed only where some parameter gets no gradient: none with monodepth2's
    multi-scale photometric loss; the coarse-scale disparity heads when only the finest disparity is used. The
    dry step changes no parameter, buffer or gradient."""
    trainer = Trainer(load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "a")), progress=False)
    batch = trainer.prepare_batch(next(iter(trainer.train_loader)))
    state = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    assert unused_parameters(trainer.model, trainer.compute_losses, batch, trainer.needs) == []
    assert all(torch.equal(v, trainer.model.state_dict()[k]) for k, v in state.items())
    assert all(p.grad is None for p in trainer.model.parameters())

    finest = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "b", "losses=[{name: test_finest_disparity}]")),
        progress=False,
    )
    unused = unused_parameters(finest.model, finest.compute_losses, batch, finest.needs)
    assert unused and all(name.startswith(("depth_net.decoder", "pose_net")) for name in unused), unused
    assert any(name.startswith("pose_net") for name in unused)
