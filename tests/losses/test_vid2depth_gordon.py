"""Tests of vid2depth's reconstruction loss (Gordon et al.'s losses: ``test_gordon.py``)."""

from __future__ import annotations

import math

import pytest
import torch

from plgin_train.losses import LOSSES
from plgin_train.losses.common import SSIM_C1, SSIM_C2, ssim_valid
from plgin_train.losses.vid2depth import Vid2DepthPhotometric, masked_l1_ssim
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS

DTYPE = torch.float64


def intrinsics(focal: float, height: int, width: int, batch: int = 1) -> torch.Tensor:
    """(B, 4, 4) intrinsics with a centred principal point."""
    K = torch.eye(4, dtype=DTYPE).repeat(batch, 1, 1)
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2] = focal, focal, (width - 1) / 2, (height - 1) / 2
    return K


def translation_x(tx: float, batch: int = 1) -> torch.Tensor:
    T = torch.eye(4, dtype=DTYPE).repeat(batch, 1, 1)
    T[:, 0, 3] = tx
    return T


def columns(values: list[float], height: int = 3) -> torch.Tensor:
    """(1, 3, height, len(values)) image whose every row and channel is ``values``."""
    return torch.tensor(values, dtype=DTYPE).expand(1, 3, height, len(values)).contiguous()


def plain_ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Independent SSIM dissimilarity: explicit loops over every 3x3 window, population (co)variances."""
    batch, channels, height, width = x.shape
    out = torch.zeros(batch, channels, height - 2, width - 2, dtype=x.dtype)
    for b in range(batch):
        for c in range(channels):
            for i in range(height - 2):
                for j in range(width - 2):
                    wx = x[b, c, i : i + 3, j : j + 3].flatten()
                    wy = y[b, c, i : i + 3, j : j + 3].flatten()
                    mx, my = wx.mean(), wy.mean()
                    vx, vy = ((wx - mx) ** 2).mean(), ((wy - my) ** 2).mean()
                    cxy = ((wx - mx) * (wy - my)).mean()
                    numerator = (2 * mx * my + SSIM_C1) * (2 * cxy + SSIM_C2)
                    s = numerator / ((mx**2 + my**2 + SSIM_C1) * (vx + vy + SSIM_C2))
                    out[b, c, i, j] = min(max((1 - s) / 2, 0.0), 1.0)
    return out


def luminance_dssim(a: float, b: float) -> float:
    """SSIM dissimilarity of two constant windows a and b: variances vanish, leaving the luminance term."""
    return (1 - (2 * a * b + SSIM_C1) / (a * a + b * b + SSIM_C1)) / 2


# ----------------------------------------------------------------------------------------------- SSIM
def test_valid_ssim_matches_plain_loops():
    generator = torch.Generator().manual_seed(0)
    x = torch.rand(2, 3, 5, 7, generator=generator, dtype=DTYPE)
    y = torch.rand(2, 3, 5, 7, generator=generator, dtype=DTYPE)
    result = ssim_valid(x, y)
    assert result.shape == (2, 3, 3, 5)
    torch.testing.assert_close(result, plain_ssim(x, y), rtol=0, atol=1e-12)
    assert ssim_valid(x, x).abs().max() < 1e-12


def test_valid_ssim_errors():
    with pytest.raises(ValueError, match="at least 3x3"):
        ssim_valid(torch.zeros(1, 1, 2, 5), torch.zeros(1, 1, 2, 5))
    with pytest.raises(ValueError, match="one size"):
        ssim_valid(torch.zeros(1, 1, 3, 5), torch.zeros(1, 1, 3, 4))
    with pytest.raises(ValueError, match="do not broadcast"):
        ssim_valid(torch.zeros(3, 1, 3, 5), torch.zeros(2, 1, 3, 5))
    with pytest.raises(ValueError, match="mask must be"):
        masked_l1_ssim(torch.zeros(1, 3, 3, 5), torch.zeros(1, 3, 3, 5), torch.ones(1, 1, 3, 4))


# -------------------------------------------------------------------------------------------- vid2depth
def shift_example(scales: tuple[int, ...] = (0,), sources: tuple[int, ...] = (1,)) -> tuple[dict, dict]:
    """3x5 images, f = 4, depth Z = 4 and tx = +1: every target pixel samples the source at u + 1.

    target columns [0.5, 0.5, 0.5, 0.5, 0.9]; source constant 0.25, so the warp is 0.25 everywhere; the last
    column lands at u = 5 > W - 0.5 = 4.5, outside the source: mask columns [1, 1, 1, 1, 0].
    The same content is put at every scale in ``scales`` and for every source in ``sources``."""
    K = intrinsics(4.0, 3, 5)
    batch, outputs = {}, {}
    for scale in scales:
        batch[("color", 0, scale)] = columns([0.5, 0.5, 0.5, 0.5, 0.9])
        batch[("K", scale)], batch[("inv_K", scale)] = K, torch.linalg.inv(K)
        outputs[("depth", 0, scale)] = torch.full((1, 1, 3, 5), 4.0, dtype=DTYPE)
        for f in sources:
            batch[("color", f, scale)] = columns([0.25] * 5)
    for f in sources:
        outputs[("T", 0, f)] = translation_x(1.0)
    return batch, outputs


def test_vid2depth_identity_pose_identical_frames_is_zero():
    """Identity motion warps each pixel onto its own centre: warped == target, so L1 = SSIM = 0 (up to the
    1e-7 that ``project`` adds to z, which moves samples by ~u 1e-7 / Z pixels)."""
    generator = torch.Generator().manual_seed(1)
    image = torch.rand(2, 3, 8, 12, generator=generator, dtype=DTYPE)
    K = intrinsics(10.0, 8, 12, batch=2)
    batch = {("color", f, 0): image for f in (0, -1, 1)}
    batch[("K", 0)], batch[("inv_K", 0)] = K, torch.linalg.inv(K)
    outputs = {("depth", 0, 0): 3 + torch.rand(2, 1, 8, 12, generator=generator, dtype=DTYPE)}
    outputs[("T", 0, -1)] = outputs[("T", 0, 1)] = torch.eye(4, dtype=DTYPE).repeat(2, 1, 1)
    terms = Vid2DepthPhotometric(scales=(0,))(batch, outputs)
    assert terms["l1"].abs() < 1e-6 and terms["ssim"].abs() < 1e-6
    torch.testing.assert_close(terms["_warped"], image, rtol=0, atol=1e-6)


def test_vid2depth_shift_by_hand():
    """L1: 12 valid pixels of |0.25 - 0.5| = 0.25 over 15 pixels = 0.2 (the masked column's 0.65 is dropped);
    normalised by the 12 valid pixels: 0.25.
    SSIM: windows centred on columns 1, 2, 3; the first two are constant 0.5 vs 0.25, so their SSIM is
    luminance_dssim(0.5, 0.25) = d; the third covers the target's 0.9 column, its value w3 from plain_ssim.
    vid2depth's average-pooled mask weighs them [1, 1, 2/3] (the third window has 6 of 9 valid pixels): mean
    (2 d + 2 w3 / 3) / 3, normalised by the pooled mask's sum 8/3. With the eroded mask [1, 1, 0]: 2 d / 3.
    Terms are l1_weight x L1 and ssim_weight x SSIM."""
    batch, outputs = shift_example()
    d = luminance_dssim(0.5, 0.25)
    w3 = plain_ssim(columns([0.25] * 3), columns([0.5, 0.5, 0.9]))[0, 0, 0, 0].item()
    terms = Vid2DepthPhotometric(scales=(0,), frame_ids=(0, 1))(batch, outputs)
    assert math.isclose(terms["l1"].item(), 0.85 * 0.2, abs_tol=1e-7)
    assert math.isclose(terms["ssim"].item(), 0.15 * (2 * d + 2 * w3 / 3) / 3, abs_tol=1e-7)
    torch.testing.assert_close(terms["_warped"], columns([0.25] * 5))
    eroded = Vid2DepthPhotometric(scales=(0,), frame_ids=(0, 1), ssim_mask="erode")(batch, outputs)
    assert math.isclose(eroded["ssim"].item(), 0.15 * 2 * d / 3, abs_tol=1e-7)
    normalised_loss = Vid2DepthPhotometric(weight=2.0, scales=(0,), frame_ids=(0, 1), normalize_by_valid=True)
    normalised = normalised_loss(batch, outputs)
    assert math.isclose(normalised["l1"].item(), 2 * 0.85 * 0.25, abs_tol=1e-7)
    assert math.isclose(normalised["ssim"].item(), 2 * 0.15 * (2 * d + 2 * w3 / 3) / (8 / 3), abs_tol=1e-7)


def test_vid2depth_sums_over_sources_and_scales():
    """Two sources x two scales of the same content give four times the single-term value; ("K", 1) is
    the one used at scale 1 (it is the same matrix here because the content is the same)."""
    single = Vid2DepthPhotometric(scales=(0,), frame_ids=(0, 1))(*shift_example())
    batch, outputs = shift_example(scales=(0, 1), sources=(-1, 1))
    total = Vid2DepthPhotometric(scales=(0, 1), frame_ids=(0, -1, 1))(batch, outputs)
    for key in ("l1", "ssim"):
        assert math.isclose(total[key].item(), 4 * single[key].item(), rel_tol=1e-12)


def test_vid2depth_all_pairs_reconstructs_both_directions_by_hand():
    """vid2depth's ordered pairs for frames (0, 1): (0, 1) as in test_vid2depth_shift_by_hand, plus frame 1
    (constant 0.25, depth 4) rebuilt from frame 0 with ("T", 1, 0) = tx -1: pixels sample u - 1, column 0
    falls outside (mask [0, 1, 1, 1, 1]; border padding reads 0.5 there) and the others read 0.5 (u - 1 <= 3).
    L1: 12 valid |0.5 - 0.25| over 15 = 0.2; SSIM: three constant windows, d each, average-pooled mask
    [2/3, 1, 1]: 8 d / 9."""
    single = Vid2DepthPhotometric(scales=(0,), frame_ids=(0, 1))(*shift_example())
    batch, outputs = shift_example()
    outputs[("depth", 1, 0)] = torch.full((1, 1, 3, 5), 4.0, dtype=DTYPE)
    outputs[("T", 1, 0)] = translation_x(-1.0)
    loss = Vid2DepthPhotometric(scales=(0,), frame_ids=(0, 1), all_pairs=True)
    assert loss.pairs == [(0, 1), (1, 0)] and loss.needs == {DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS}
    total = loss(batch, outputs)
    d = luminance_dssim(0.5, 0.25)
    assert math.isclose(total["l1"].item(), 2 * 0.85 * 0.2, abs_tol=1e-7)
    forward = single["ssim"].item()  # the (0, 1) pair, derived in test_vid2depth_shift_by_hand
    assert math.isclose(total["ssim"].item(), forward + 0.15 * 8 * d / 9, abs_tol=1e-7)
    assert math.isclose(total["l1"].item(), 2 * single["l1"].item(), rel_tol=1e-12)


def test_vid2depth_gradients_reach_depth_and_pose():
    batch, outputs = shift_example()
    batch[("color", 1, 0)] = torch.rand(1, 3, 3, 5, generator=torch.Generator().manual_seed(2), dtype=DTYPE)
    depth = outputs[("depth", 0, 0)].clone().requires_grad_()
    pose = outputs[("T", 0, 1)].clone().requires_grad_()
    outputs[("depth", 0, 0)], outputs[("T", 0, 1)] = depth, pose
    terms = Vid2DepthPhotometric(scales=(0,), frame_ids=(0, 1))(batch, outputs)
    (terms["l1"] + terms["ssim"]).backward()
    assert depth.grad.abs().sum() > 0 and pose.grad.abs().sum() > 0


def test_vid2depth_errors_and_registry():
    with pytest.raises(ValueError, match="vid2depth_photometric: frame_ids .* no source"):
        Vid2DepthPhotometric(frame_ids=(0,))
    with pytest.raises(ValueError, match="vid2depth_photometric: scales must not be empty"):
        Vid2DepthPhotometric(scales=())
    with pytest.raises(ValueError, match="ssim_mask must be one of"):
        Vid2DepthPhotometric(ssim_mask="min")
    batch, outputs = shift_example()
    with pytest.raises(KeyError, match=r"vid2depth_photometric: batch has no key \('color', 0, 1\)"):
        Vid2DepthPhotometric(scales=(0, 1), frame_ids=(0, 1))(batch, outputs)
    del outputs[("T", 0, 1)]
    with pytest.raises(KeyError, match=r"vid2depth_photometric: outputs has no key \('T', 0, 1\)"):
        Vid2DepthPhotometric(scales=(0,), frame_ids=(0, 1))(batch, outputs)
    built = LOSSES.build("vid2depth_photometric", {"weight": 0.5}, where="losses.0", frame_ids=(0, -1, 1))
    assert isinstance(built, Vid2DepthPhotometric) and built.source_ids == [-1, 1] and built.needs == frozenset()
    assert (built.l1_weight, built.ssim_weight, built.scales) == (0.85, 0.15, [0, 1, 2, 3])
