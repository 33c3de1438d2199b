"""Mixed precision (``train.amp``): the networks run under autocast, every loss and all geometry in float32.

CPU autocast (bfloat16) stands in for CUDA's here: the rules that put a matmul in the autocast dtype are the same,
and a bfloat16 projection of a 640-pixel-wide image is off by pixels.
"""

from __future__ import annotations

import pytest
import torch

import tests.test_configs as shipped
from plgin_train.config import load_config
from plgin_train.geometry.camera import backproject, project, transform_points, warp_image
from plgin_train.geometry.pose import pose_vec_to_transform
from plgin_train.losses import LOSSES, Loss, build_loss
from plgin_train.model import build_model
from plgin_train.registry import ConfigError
from plgin_train.trainer import Trainer, compute_loss_terms
from tests.test_trainer import parameters, tiny_overrides

BF16 = dict(device_type="cpu", dtype=torch.bfloat16)


@LOSSES.register("test_amp_probe")
class AmpProbe(Loss):
    """Test-only loss: records whether autocast is on and the dtype of the disparity it is given, and returns the
    mean disparity; at its call ``nan_at`` (1-based) the term is NaN."""

    def __init__(self, *, weight: float = 1.0, nan_at: int = 0):
        super().__init__()
        self.weight, self.nan_at, self.calls, self.seen = weight, nan_at, 0, []

    def forward(self, batch, outputs):
        self.calls += 1
        disp = outputs[("disp", 0, 0)]
        self.seen.append((torch.is_autocast_enabled("cpu"), disp.dtype))
        value = disp.mean() * self.weight
        return {"mean_disp": value * float("nan") if self.calls == self.nan_at else value}


def _camera(batch: int, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    K = torch.eye(4).repeat(batch, 1, 1)
    K[:, 0, 0], K[:, 1, 1] = 0.58 * width, 1.92 * height
    K[:, 0, 2], K[:, 1, 2] = (width - 1) / 2, (height - 1) / 2
    return K, torch.linalg.inv(K)


def test_geometry_under_autocast_equals_float32():
    """Back-projection, transform and projection at 640x192 give the float32 pixels exactly under bf16 autocast,
    whereas the same maths with autocast left on (the undecorated function) is off by more than a tenth of a pixel:
    the test can see the error it guards against."""
    generator = torch.Generator().manual_seed(0)
    K, inv_K = _camera(2, 192, 640)
    depth = 1.0 + 79.0 * torch.rand(2, 1, 192, 640, generator=generator)
    T = pose_vec_to_transform(0.01 * torch.randn(2, 3, generator=generator), torch.tensor([[0.0, 0.0, 1.0]] * 2))

    def pixels(unwrap: bool) -> torch.Tensor:
        functions = (backproject, transform_points, project)
        bp, tp, pr = (f.__wrapped__ if unwrap else f for f in functions)
        return pr(tp(T, bp(depth, inv_K)), K)[0]

    reference = pixels(unwrap=False)
    with torch.autocast(**BF16):
        decorated, raw = pixels(unwrap=False), pixels(unwrap=True)
        T_amp = pose_vec_to_transform(0.01 * torch.ones(2, 3, dtype=torch.bfloat16), torch.ones(2, 3))
    assert decorated.dtype == torch.float32 and T_amp.dtype == torch.float32
    torch.testing.assert_close(decorated, reference, rtol=0, atol=0)
    assert (raw.float() - reference).abs().max() > 0.1

    source = torch.rand(2, 3, 192, 640, generator=generator)
    warped, valid = warp_image(source, depth, T, K, inv_K)
    with torch.autocast(**BF16):
        warped_amp, valid_amp = warp_image(source.bfloat16(), depth.bfloat16(), T, K, inv_K)
    expected, _ = warp_image(source.bfloat16().float(), depth.bfloat16().float(), T, K, inv_K)
    assert warped_amp.dtype == torch.float32
    torch.testing.assert_close(warped_amp, expected, rtol=0, atol=0)
    assert torch.equal(valid_amp, warp_image(source, depth.bfloat16().float(), T, K, inv_K)[1])
    assert warped.shape == warped_amp.shape and valid.dtype == valid_amp.dtype


#: Configs whose losses together are every registered loss.
LOSS_CONFIGS = ("monodepth2_wcl", "zhou_wcl", "vid2depth", "gordon", "gordon_wcl")


def test_every_loss_term_under_autocast_equals_its_float32_value():
    """On the same bfloat16 network outputs, each term of every registered loss computed by the trainer's
    ``compute_loss_terms`` inside a bf16 autocast region equals the float32 computation on those outputs (cast to
    float32) outside it, to 1e-5 relative. Random draws inside the losses (tie-break noise, grid offsets) are
    seeded identically for both."""
    covered: set[str] = set()
    for name in LOSS_CONFIGS:
        cfg = load_config(shipped.CONFIGS / f"{name}.yaml")
        torch.manual_seed(0)
        model = build_model(cfg)
        losses = [build_loss(e, f"losses.{i}", frame_ids=cfg.data.frame_ids) for i, e in enumerate(cfg.losses)]
        labels = [e["name"] for e in cfg.losses]
        covered |= set(labels)
        needs = set().union(*(loss.needs for loss in losses))
        batch = shipped.fake_batch(cfg.data.frame_ids, batch_size=2)
        with torch.no_grad():
            outputs = {k: v.bfloat16() for k, v in model(batch, needs).items()}  # what autocast networks return
            torch.manual_seed(1)
            reference = compute_loss_terms(losses, labels, batch, {k: v.float() for k, v in outputs.items()})[1]
            torch.manual_seed(1)
            with torch.autocast(**BF16):
                amp_total, amp, _ = compute_loss_terms(losses, labels, batch, outputs)
        assert amp.keys() == reference.keys()
        assert amp_total.dtype == torch.float32
        for key, value in reference.items():
            assert amp[key].dtype == torch.float32, key
            assert torch.isfinite(value) and value != 0, f"{name}: {key} = {value}"
            torch.testing.assert_close(amp[key], value, rtol=1e-5, atol=0, msg=f"{name}: {key}")
    registered = {n for n in LOSSES.names() if not n.startswith("test_")}
    assert covered == registered


def test_fp16_on_cpu_is_refused_with_the_key(synthetic_raw_root, tmp_path):
    cfg = load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "fp16", "train.device=cpu", "train.amp=fp16"))
    with pytest.raises(ConfigError, match=r"^'train.amp': fp16 needs a CUDA device .* use train.amp=bf16 on the CPU$"):
        Trainer(cfg, progress=False)


def _bf16_run(root, out, steps: int, nan_at: int, extra: tuple[str, ...] = ()) -> Trainer:
    overrides = tiny_overrides(
        root,
        out,
        "data.width=64",
        "train.device=cpu",
        "train.amp=bf16",
        f"train.max_steps={steps}",
        "train.max_nonfinite_steps=2",
        f"losses=[{{name: test_amp_probe, nan_at: {nan_at}}}, {{name: monodepth2_photometric}}]",
        *extra,
    )
    trainer = Trainer(load_config(None, overrides), progress=False)
    trainer.train()
    return trainer


def test_cpu_bf16_steps_skip_and_resume_exactly(synthetic_raw_root, tmp_path):
    """``train.amp=bf16`` on the CPU: the networks' outputs reach the losses as float32 with autocast off; a step
    whose loss is NaN is skipped; and 1 + 1 steps with a resume in between (the skip in the second run) equal 2
    steps straight, with the weights moved."""
    straight = _bf16_run(synthetic_raw_root, tmp_path / "a", steps=2, nan_at=2)
    probe = straight.losses[0]
    # 3 training calls (one skipped) and the validation at the last step
    assert probe.calls == 4 and probe.seen == [(False, torch.float32)] * 4
    assert (straight.step, straight.nonfinite_total) == (2, 1)
    assert straight.amp_dtype == torch.bfloat16
    with torch.no_grad(), torch.autocast(**BF16):
        batch = straight.prepare_batch(next(iter(straight.train_loader)))
        assert straight.model(batch, straight.needs)[("disp", 0, 0)].dtype == torch.bfloat16

    first = _bf16_run(synthetic_raw_root, tmp_path / "b", steps=1, nan_at=0)
    resumed = _bf16_run(synthetic_raw_root, tmp_path / "b", steps=2, nan_at=1, extra=("train.resume=auto",))
    assert (resumed.step, resumed.nonfinite_total) == (2, 1)
    torch.testing.assert_close(parameters(resumed), parameters(straight), rtol=0, atol=0)
    assert not torch.equal(parameters(first), parameters(straight))
