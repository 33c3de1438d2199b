"""Tests of Gordon et al.'s losses (depth_from_video_in_the_wild): weighted SSIM, depth-proximity weight,
photometric term, smoothness of every frame, normalised cycle consistency, and the learned-intrinsics look-up."""

from __future__ import annotations

import math

import pytest
import torch

from plgin_train.geometry.pose import axis_angle_to_matrix, invert_transform, make_transform
from plgin_train.losses import LOSSES
from plgin_train.losses.common import SSIM_C1, SSIM_C2, fetch_intrinsics, ssim_valid
from plgin_train.losses.depth_consistency import DepthConsistencyLoss
from plgin_train.losses.gordon import (
    GORDON_SSIM_C2,
    GordonPhotometric,
    GordonSmoothness,
    PoseCycleConsistency,
    depth_proximity_weight,
    pose_cycle_errors,
    weighted_ssim,
)
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS

DTYPE = torch.float64


def intrinsics(focal: float, height: int, width: int) -> torch.Tensor:
    """(1, 4, 4) intrinsics with a centred principal point."""
    K = torch.eye(4, dtype=DTYPE)[None].clone()
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2] = focal, focal, (width - 1) / 2, (height - 1) / 2
    return K


def translation_x(tx: float) -> torch.Tensor:
    T = torch.eye(4, dtype=DTYPE)[None].clone()
    T[:, 0, 3] = tx
    return T


def columns(values: list[float], height: int = 3) -> torch.Tensor:
    """(1, 3, height, len(values)) image whose every row and channel is ``values``."""
    return torch.tensor(values, dtype=DTYPE).expand(1, 3, height, len(values)).contiguous()


# ------------------------------------------------------------------------------------------- weighted SSIM
def test_weighted_ssim_ignores_luminance_with_infinite_c1():
    """c1 = inf drops the luminance factor: two constant images of different brightness have no variance,
    so SSIM = (0 + c2) / (0 + c2) = 1 and the dissimilarity is 0 (up to the float64 rounding of E[x^2] - mu^2,
    ~1e-16, divided by c2 = 9e-6); the pooled weight is the 3x3 mean of w."""
    x, y = torch.full((1, 3, 4, 5), 0.2, dtype=DTYPE), torch.full((1, 3, 4, 5), 0.9, dtype=DTYPE)
    weight = torch.full((1, 1, 4, 5), 0.3, dtype=DTYPE)
    dissimilarity, pooled = weighted_ssim(x, y, weight)
    assert dissimilarity.shape == (1, 3, 2, 3) and pooled.shape == (1, 1, 2, 3)
    assert dissimilarity.abs().max() < 1e-10
    assert torch.allclose(pooled, torch.full_like(pooled, 0.3), atol=1e-15)


def test_weighted_ssim_single_window_by_hand():
    """One 3x3 window, x = 1 at the centre and 0 elsewhere, y = 0, weight 1 at the centre only.
    Weighted means use w + 0.01 normalised by its sum: the centre's share is p = 1.01 / (1 + 9 x 0.01) = 1.01/1.09,
    so mu_x = p, sigma_x = p - p^2 = p (1 - p), sigma_y = sigma_xy = 0 and SSIM = c2 / (sigma_x + c2):
    dissimilarity (1 - SSIM) / 2 = sigma_x / (2 (sigma_x + c2)) with c2 = 9e-6; pooled weight 1/9."""
    x = torch.zeros(1, 1, 3, 3, dtype=DTYPE)
    x[..., 1, 1] = 1.0
    weight = x.clone()
    dissimilarity, pooled = weighted_ssim(x, torch.zeros_like(x), weight)
    p = 1.01 / 1.09
    sigma = p * (1 - p)
    assert math.isclose(dissimilarity.item(), sigma / (2 * (sigma + 9e-6)), rel_tol=1e-12)
    assert math.isclose(pooled.item(), 1 / 9, rel_tol=1e-12)
    assert GORDON_SSIM_C2 == 9e-6


def test_weighted_ssim_inverted_stripes_by_hand():
    """Columns (a, b, a, b, a) against (b, a, b, a, b), a = 0.2, b = 0.6, uniform weights: every 3x3 window
    holds the pattern (a, b, a) or (b, a, b) in x and its complement in y, so sigma_x = sigma_y =
    (2/9)(a - b)^2 = 8/225 = s and sigma_xy = -s: SSIM = (c2 - 2 s) / (c2 + 2 s), dissimilarity 2 s / (2 s + c2)."""
    x, y = columns([0.2, 0.6, 0.2, 0.6, 0.2]), columns([0.6, 0.2, 0.6, 0.2, 0.6])
    dissimilarity, _ = weighted_ssim(x, y, torch.ones(1, 1, 3, 5, dtype=DTYPE))
    s = 8 / 225
    assert torch.allclose(dissimilarity, torch.full_like(dissimilarity, 2 * s / (2 * s + 9e-6)), rtol=1e-10)


def test_weighted_ssim_with_uniform_weights_and_finite_constants_is_plain_ssim():
    """With a constant weight the weighted moments are plain window means, so with the usual (c1, c2) the
    result is the project's unweighted ``ssim_valid`` (an independent implementation of the same formula)."""
    generator = torch.Generator().manual_seed(0)
    x, y = (
        torch.rand(2, 3, 6, 7, generator=generator, dtype=DTYPE),
        torch.rand(2, 3, 6, 7, generator=generator, dtype=DTYPE),
    )
    dissimilarity, _ = weighted_ssim(x, y, torch.full((2, 1, 6, 7), 0.7, dtype=DTYPE), c1=SSIM_C1, c2=SSIM_C2)
    assert torch.allclose(dissimilarity, ssim_valid(x, y), atol=1e-12)


def test_weighted_ssim_errors():
    x = torch.zeros(1, 3, 4, 4)
    with pytest.raises(ValueError, match="both infinite"):
        weighted_ssim(x, x, torch.zeros(1, 1, 4, 4), c1=math.inf, c2=math.inf)
    with pytest.raises(ValueError, match=r"weight must be \(B, 1, H, W\)"):
        weighted_ssim(x, x, torch.zeros(1, 3, 4, 4))
    with pytest.raises(ValueError, match="at least 3x3"):
        weighted_ssim(torch.zeros(1, 3, 2, 4), torch.zeros(1, 3, 2, 4), torch.zeros(1, 1, 2, 4))


def test_depth_proximity_weight_by_hand():
    """d = resampled - z = (0, 1, -1, 0); valid (1, 1, 1, 0); closer (0, 1, 0, 0).
    M = sum(d^2 closer) / (sum(closer) + 1) + 1e-4 = 1 / 2 + 1e-4; w = M / (d^2 + M) * valid
    = (1, M / (1 + M), M / (1 + M), 0)."""
    resampled = torch.full((1, 1, 1, 4), 2.0, dtype=DTYPE)
    z = torch.tensor([2.0, 1.0, 3.0, 2.0], dtype=DTYPE).view(1, 1, 1, 4)
    valid = torch.tensor([True, True, True, False]).view(1, 1, 1, 4)
    closer = valid & (z < resampled)
    M = 0.5 + 1e-4
    expected = torch.tensor([1.0, M / (1 + M), M / (1 + M), 0.0], dtype=DTYPE).view(1, 1, 1, 4)
    assert torch.allclose(depth_proximity_weight(resampled, z, valid, closer), expected, atol=1e-15)


# ------------------------------------------------------------------------------------------- photometric
def stripes_example() -> tuple[dict, dict]:
    """Identity motion, 3x5 images, f = 4: target columns (0.2, 0.6, 0.2, 0.6, 0.2) at depth 4; the source
    shows the complement (0.6, 0.2, ...) at depth 5, so each target pixel samples the source pixel it sits on."""
    K = intrinsics(4.0, 3, 5)
    batch = {("color", 0, 0): columns([0.2, 0.6, 0.2, 0.6, 0.2]), ("color", 1, 0): columns([0.6, 0.2, 0.6, 0.2, 0.6])}
    batch[("K", 0)], batch[("inv_K", 0)] = K, torch.linalg.inv(K)
    outputs = {
        ("depth", 0, 0): torch.full((1, 1, 3, 5), 4.0, dtype=DTYPE),
        ("depth", 1, 0): torch.full((1, 1, 3, 5), 5.0, dtype=DTYPE),
        ("T", 0, 1): torch.eye(4, dtype=DTYPE)[None],
        ("T", 1, 0): torch.eye(4, dtype=DTYPE)[None],
    }
    return batch, outputs


def test_gordon_photometric_by_hand():
    """0 <- 1: every target point (z' = 4) lies in front of the source surface (5): all 15 pixels are closer,
    L1 = |0.2 - 0.6| = 0.4. d = 5 - 4 = 1 everywhere, M = 15 / 16 + 1e-4, w = M / (1 + M) uniform, and the
    windows see inverted stripes (s = 8/225): SSIM term = w x 2 s / (2 s + 9e-6). Weighted 0.85 and 3.0 x 0.5.
    1 <- 0 (both directions): the source's points (z' = 5) lie behind the target's surface (4): nothing is
    closer, L1 = 0, and M = 0 / (0 + 1) + 1e-4, so the SSIM term only adds w' = 1e-4 / (1 + 1e-4) times the same
    dissimilarity. Tolerance 1e-6: ``project`` divides by z + 1e-7, which moves each sample by ~1e-7 pixel."""
    batch, outputs = stripes_example()
    s = 8 / 225
    dissimilarity = 2 * s / (2 * s + 9e-6)
    M = 15 / 16 + 1e-4
    forward = GordonPhotometric(frame_ids=(0, 1), both_directions=False)(batch, outputs)
    assert math.isclose(forward["l1"].item(), 0.85 * 0.4, rel_tol=1e-6)
    assert math.isclose(forward["ssim"].item(), 3.0 * 0.5 * dissimilarity * M / (1 + M), rel_tol=1e-6)
    both = GordonPhotometric(frame_ids=(0, 1))(batch, outputs)
    assert math.isclose(both["l1"].item(), 0.85 * 0.4, rel_tol=1e-6)
    backward = 3.0 * 0.5 * dissimilarity * 1e-4 / (1 + 1e-4)
    assert math.isclose(both["ssim"].item(), forward["ssim"].item() + backward, rel_tol=1e-6)
    assert torch.allclose(both["_warped"], batch[("color", 1, 0)])


def test_gordon_photometric_gradients_reach_depth_pose_and_learned_intrinsics():
    """The learned intrinsics in the outputs are what warps the images (``fetch_intrinsics``), so they get the
    photometric gradient; the batch's calibration gets none."""
    batch, outputs = stripes_example()
    outputs[("K", 0)] = batch[("K", 0)].clone().requires_grad_(True)
    outputs[("inv_K", 0)] = torch.linalg.inv(outputs[("K", 0)])
    outputs[("T", 0, 1)] = translation_x(0.3).requires_grad_(True)
    outputs[("depth", 0, 0)].requires_grad_(True)
    batch[("K", 0)].requires_grad_(True)
    terms = GordonPhotometric(frame_ids=(0, 1), both_directions=False)(batch, outputs)
    (terms["l1"] + terms["ssim"]).backward()
    for tensor in (outputs[("K", 0)], outputs[("T", 0, 1)], outputs[("depth", 0, 0)]):
        assert tensor.grad is not None and tensor.grad.abs().sum() > 0
    assert batch[("K", 0)].grad is None


def test_gordon_photometric_needs_errors_and_registry():
    assert GordonPhotometric().needs == frozenset({DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS})
    assert GordonPhotometric(both_directions=False).needs == frozenset({DEPTH_ALL_FRAMES})
    built = LOSSES.build("gordon_photometric", {}, where="losses.0", frame_ids=(0, -1, 1))
    assert isinstance(built, GordonPhotometric)
    assert (built.l1_weight, built.ssim_weight, built.scales, built.both_directions) == (0.85, 3.0, [0], True)
    with pytest.raises(ValueError, match="gordon_photometric: frame_ids .* no source"):
        GordonPhotometric(frame_ids=(0,))
    batch, outputs = stripes_example()
    del outputs[("depth", 1, 0)]
    with pytest.raises(KeyError, match=r"gordon_photometric: outputs has no key \('depth', 1, 0\)"):
        GordonPhotometric(frame_ids=(0, 1))(batch, outputs)


# -------------------------------------------------------------------------------------------- smoothness
def test_gordon_smoothness_sums_every_frame_by_hand():
    """Inverse depth columns (1, 2, 3) in every frame: mean-normalised (0.5, 1, 1.5), |dx| = 0.5, dy = 0.
    Image columns (0, 1, 1): edge weights exp(-1) and exp(0), so each frame gives 0.25 (e^-1 + 1); three frames
    are summed (not averaged), times 1e-2."""
    depth = (1.0 / torch.tensor([1.0, 2.0, 3.0], dtype=DTYPE)).expand(1, 1, 2, 3).contiguous()
    image = columns([0.0, 1.0, 1.0], height=2)
    batch = {("color", f, 0): image for f in (0, -1, 1)}
    outputs = {("depth", f, 0): depth for f in (0, -1, 1)}
    terms = GordonSmoothness()(batch, outputs)
    assert math.isclose(terms["smoothness"].item(), 1e-2 * 3 * 0.25 * (math.exp(-1) + 1), rel_tol=1e-6)
    assert GordonSmoothness.needs == frozenset({DEPTH_ALL_FRAMES})
    with pytest.raises(KeyError, match=r"gordon_smoothness: outputs has no key \('depth', 1, 0\)"):
        GordonSmoothness()(batch, {("depth", 0, 0): depth, ("depth", -1, 0): depth})


# ------------------------------------------------------------------------------------- cycle consistency
def rotation_z(angle: float) -> torch.Tensor:
    c, s = math.cos(angle), math.sin(angle)
    return make_transform(
        torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=DTYPE), torch.zeros(3, dtype=DTYPE)
    )[None]


@pytest.mark.parametrize("a, b", [(0.2, -0.1), (0.2, 0.2), (0.3, -0.3)])
def test_rotation_cycle_is_normalised_by_the_rotations(a: float, b: float):
    """Rz(a) then Rz(b): R_c = Rz(a + b), and ||Rz(t) - I||^2 = 4 (1 - cos t), the same 1/9 in every mean, so
    the error is (1 - cos(a + b)) / ((1 - cos a) + (1 - cos b)): 0 for exact inverses, ~2 for equal rotations
    (which should have been opposite) whatever their size."""
    rotation, translation = pose_cycle_errors(rotation_z(a), rotation_z(b))
    expected = (1 - math.cos(a + b)) / ((1 - math.cos(a)) + (1 - math.cos(b)))
    assert math.isclose(rotation.item(), expected, rel_tol=1e-9, abs_tol=1e-15)
    assert translation.item() == 0.0


def test_cycle_of_exact_inverse_is_zero():
    """("T", f, 0) = invert(("T", 0, f)), what the model returns with reverse_pose: invert: the cycle is the
    identity, so both terms vanish up to float64 rounding, for any motion."""
    generator = torch.Generator().manual_seed(3)
    forward = make_transform(
        axis_angle_to_matrix(0.3 * torch.randn(4, 3, generator=generator, dtype=DTYPE)),
        torch.randn(4, 3, generator=generator, dtype=DTYPE),
    )
    rotation, translation = pose_cycle_errors(forward, invert_transform(forward))
    assert rotation.abs().max() < 1e-12 and translation.abs().max() < 1e-12
    outputs = {("T", 0, 1): forward, ("T", 1, 0): invert_transform(forward)}
    terms = PoseCycleConsistency(frame_ids=(0, 1), occlusion_mask=False)({}, outputs)
    assert terms["rotation_cycle"].abs() < 1e-12 and terms["translation_cycle"].abs() < 1e-12


def test_cycle_of_hand_made_pair_both_orders():
    """T_0f: R = I, t = (1, 0, 0); T_f0: R = Rz(90 deg), t = (0, 1, 0).
    Order (0, f): C = T_f0 T_0f, t_c = Rz t_0f + t_f0 = (0, 2, 0): 4 / (1 + 1) = 2. Order (f, 0): t_c =
    t_f0 + t_0f = (1, 1, 0): 2 / 2 = 1. Rotation: mean((Rz - I)^2) / (0 + mean((Rz - I)^2)) = 1 in both orders.
    Two sources with this pair, no mask: rotation_cycle = 1e-3 x 2 x 2 x 1, translation_cycle = 1e-2 x 2 x (2 + 1)."""
    forward = make_transform(torch.eye(3, dtype=DTYPE), torch.tensor([1.0, 0, 0], dtype=DTYPE))[None]
    backward = rotation_z(math.pi / 2)
    backward[:, 1, 3] = 1.0
    rotation, translation = pose_cycle_errors(forward, backward)
    assert math.isclose(rotation.item(), 1.0, rel_tol=1e-12) and math.isclose(translation.item(), 2.0, rel_tol=1e-12)
    rotation, translation = pose_cycle_errors(backward, forward)
    assert math.isclose(rotation.item(), 1.0, rel_tol=1e-12) and math.isclose(translation.item(), 1.0, rel_tol=1e-12)
    outputs = {("T", 0, f): forward for f in (-1, 1)} | {("T", f, 0): backward for f in (-1, 1)}
    terms = PoseCycleConsistency(frame_ids=(0, -1, 1), occlusion_mask=False)({}, outputs)
    assert math.isclose(terms["rotation_cycle"].item(), 1e-3 * 4, rel_tol=1e-12)
    assert math.isclose(terms["translation_cycle"].item(), 1e-2 * 6, rel_tol=1e-12)


def test_translation_cycle_weighted_by_the_closer_fraction():
    """3x5 images, f = 4; depth 4 in frame 0 and 5 in frame 1; T_01 = T_10 = tx +1 (not inverses): t_c = 2,
    translation error 4 / 2 = 2 in both orders, rotation 0.
    Order (0, 1) weighs by frame 1's points moved into camera 0 with T_10: z' = 5 behind frame 0's 4, none closer.
    Order (1, 0) by frame 0's points moved into camera 1 with T_01: u' = u + 4 x 1 / 4 = u + 1, inside for
    columns 0..3, and z' = 4 < 5: closer fraction 4/5. translation_cycle = 1e-2 x (0 x 2 + 0.8 x 2)."""
    K = intrinsics(4.0, 3, 5)
    batch = {("K", 0): K, ("inv_K", 0): torch.linalg.inv(K)}
    outputs = {
        ("depth", 0, 0): torch.full((1, 1, 3, 5), 4.0, dtype=DTYPE),
        ("depth", 1, 0): torch.full((1, 1, 3, 5), 5.0, dtype=DTYPE),
        ("T", 0, 1): translation_x(1.0),
        ("T", 1, 0): translation_x(1.0),
    }
    terms = PoseCycleConsistency(frame_ids=(0, 1))(batch, outputs)
    assert math.isclose(terms["translation_cycle"].item(), 1e-2 * 0.8 * 2, rel_tol=1e-9)
    assert terms["rotation_cycle"].item() == 0.0


def test_cycle_needs_errors_and_registry():
    assert PoseCycleConsistency().needs == frozenset({POSE_BOTH_DIRECTIONS, DEPTH_ALL_FRAMES})
    assert PoseCycleConsistency(occlusion_mask=False).needs == frozenset({POSE_BOTH_DIRECTIONS})
    built = LOSSES.build("pose_cycle_consistency", {"rotation_weight": 0.5}, where="losses.3", frame_ids=(0, 1))
    assert isinstance(built, PoseCycleConsistency) and built.rotation_weight == 0.5 and built.translation_weight == 1e-2
    with pytest.raises(KeyError, match=r"pose_cycle_consistency: outputs has no key \('T', 1, 0\)"):
        built({}, {("T", 0, 1): torch.eye(4)[None]})
    with pytest.raises(ValueError, match=r"T_b_to_a must have shape \(B, 4, 4\)"):
        pose_cycle_errors(torch.eye(4)[None], torch.eye(3)[None])
    with pytest.raises(ValueError, match="no source"):
        PoseCycleConsistency(frame_ids=(0,))


# ------------------------------------------------------------------------------------- learned intrinsics
def test_fetch_intrinsics_prefers_the_outputs():
    """The model's learned ("K", s) wins over the batch's calibration; without it the batch's is used; a
    missing key names the loss and the container."""
    batch = {("K", 0): torch.eye(4)[None], ("inv_K", 0): torch.eye(4)[None]}
    learned = 2 * torch.eye(4)[None]
    K, inv_K = fetch_intrinsics(batch, {("K", 0): learned, ("inv_K", 0): learned / 4}, 0, "x")
    assert K is not batch[("K", 0)] and torch.equal(K, learned) and torch.equal(inv_K, learned / 4)
    K, inv_K = fetch_intrinsics(batch, {}, 0, "x")
    assert K is batch[("K", 0)] and inv_K is batch[("inv_K", 0)]
    with pytest.raises(KeyError, match=r"depth_consistency: batch has no key \('K', 1\)"):
        fetch_intrinsics(batch, {}, 1, "depth_consistency")


def test_depth_consistency_uses_the_learned_intrinsics():
    """f = 4 (the true camera, in the outputs), depth 4 in frame 0 and 5 in frame 1, T_01 = tx +1, T_10 = tx -1.
    E(0 <- 1): frame 1's points (z' = 5) lie behind frame 0's 4: no closer pixel. E(1 <- 0): frame 0's points
    shift by 4 x 1 / 4 = 1 pixel, columns 0..3 land inside, z' = 4 < 5: error 1 on 12 of 15 pixels, mean 0.8.
    Loss 1e-2 x 0.8. The batch holds a wrong calibration (f = 8: a 2-pixel shift, 9 of 15 pixels, 0.6) that
    must not be used."""
    batch, outputs = stripes_example()
    outputs[("K", 0)], outputs[("inv_K", 0)] = batch[("K", 0)], batch[("inv_K", 0)]
    outputs[("T", 0, 1)], outputs[("T", 1, 0)] = translation_x(1.0), translation_x(-1.0)
    wrong = intrinsics(8.0, 3, 5)
    batch[("K", 0)], batch[("inv_K", 0)] = wrong, torch.linalg.inv(wrong)
    loss = DepthConsistencyLoss(frame_ids=(0, 1))(batch, outputs)["depth_consistency"]
    assert math.isclose(loss.item(), 1e-2 * 0.8, rel_tol=1e-9)
    del outputs[("K", 0)], outputs[("inv_K", 0)]
    loss = DepthConsistencyLoss(frame_ids=(0, 1))(batch, outputs)["depth_consistency"]
    assert math.isclose(loss.item(), 1e-2 * 0.6, rel_tol=1e-9)
