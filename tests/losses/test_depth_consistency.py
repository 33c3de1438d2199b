"""Tests of Gordon et al.'s depth consistency loss on analytic scenes and hand-made depth maps."""

from __future__ import annotations

import pytest
import torch

from plgin_train.geometry.camera import pixel_grid
from plgin_train.losses import LOSSES
from plgin_train.losses.depth_consistency import DepthConsistencyLoss, depth_consistency_error
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS
from tests.losses.conftest import ROT_Z_90, identity, intrinsics, make_inputs, translations_both_ways


def plane_depth(normal: torch.Tensor, distance: float, K: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(1, 1, H, W) depth of the plane n.X = d: the point s r on the ray r = K^-1 [u, v, 1] has s = d / (n.r)."""
    pixels = pixel_grid(height, width, dtype=K.dtype).reshape(3, -1)
    rays = (torch.linalg.inv(K[0, :3, :3]) @ pixels).reshape(3, height, width)
    return (distance / (normal.reshape(3, 1, 1) * rays).sum(0)).reshape(1, 1, height, width)


def test_registered_with_needs() -> None:
    assert LOSSES.get("depth_consistency") is DepthConsistencyLoss
    assert DepthConsistencyLoss.needs == {DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS}


def test_closer_mask_and_errors_on_a_hand_made_example() -> None:
    """Identity motion: every pixel of j lands on the same pixel of i with z' = D_j, so closer = D_j < D_i
    and the error is D_i - D_j there. D_i = 2 everywhere, D_j = [[1, 3, 2], [1.5, 2.5, 0.5]]: closer =
    [[T, F, F], [T, F, T]] (equal depths are not closer), errors [[1, 0, 0], [0.5, 0, 1.5]]."""
    depth_i = torch.full((1, 1, 2, 3), 2.0)
    depth_j = torch.tensor([[[[1.0, 3.0, 2.0], [1.5, 2.5, 0.5]]]])
    K = intrinsics(1, 2, 3)
    for align_corners in (True, False):
        error, closer = depth_consistency_error(depth_i, depth_j, identity(1), K, torch.linalg.inv(K), align_corners)
        assert closer.tolist() == [[[[True, False, False], [True, False, True]]]]
        torch.testing.assert_close(error, torch.tensor([[[[1.0, 0.0, 0.0], [0.5, 0.0, 1.5]]]]), rtol=0.0, atol=1e-5)


def test_constant_depths_give_the_hand_computed_loss() -> None:
    """Identity motion, D_0 = 10, D_1 = 9: warping 1 into 0 gives z' = 9 < 10 everywhere (error 1), warping 0
    into 1 gives z' = 10 > 9 (never closer). Loss = weight * (1 + 0)."""
    batch, outputs = make_inputs(
        {0: torch.full((2, 1, 4, 5), 10.0), 1: torch.full((2, 1, 4, 5), 9.0)},
        {(0, 1): identity(2), (1, 0): identity(2)},
    )
    loss = DepthConsistencyLoss(weight=0.3, frame_ids=(0, 1))(batch, outputs)["depth_consistency"]
    assert loss.item() == pytest.approx(0.3, rel=1e-5)


def test_zero_under_a_true_rotation_and_positive_with_swapped_directions() -> None:
    """Camera f = camera 0 rotated by +90 degrees about the optical axis (("T", 0, f) = R), square 8 x 8 image,
    principal point 3.5: pixel (u, v) of 0 lands exactly on pixel (7 - v, u) of f with unchanged depth, so
    D_f[i, j] = D_0[7 - j, i] and both directions agree exactly for any depth map. With the transforms
    swapped the warp is a 180 degree turn, and a random depth map has closer points."""
    generator = torch.Generator().manual_seed(0)
    depth_0 = 5.0 + 5.0 * torch.rand(2, 1, 8, 8, generator=generator)
    depth_f = depth_0.flip(-2).transpose(-2, -1)
    rotation = ROT_Z_90.expand(2, 4, 4).clone()
    loss = DepthConsistencyLoss(weight=1.0, frame_ids=(0, 1))
    batch, outputs = make_inputs({0: depth_0, 1: depth_f}, {(0, 1): rotation, (1, 0): rotation.transpose(1, 2)})
    assert loss(batch, outputs)["depth_consistency"].item() < 1e-5
    batch, outputs = make_inputs({0: depth_0, 1: depth_f}, {(0, 1): rotation.transpose(1, 2), (1, 0): rotation})
    assert loss(batch, outputs)["depth_consistency"].item() > 0.1


@pytest.mark.parametrize("align_corners", [True, False])
def test_tilted_plane_under_a_general_motion(align_corners: bool) -> None:
    """A tilted plane n.X = d seen from camera 0 and from camera f with ("T", 0, f) = (R, t): in f's frame the
    plane is (R n).X = d + (R n).t, so both depth maps are analytic and agree under the motion. The only error
    left is bilinear interpolation of D_i, which is not linear in the pixels: at most
    (max|D_uu| + max|D_vv|) / 8 per sample (unit pixel spacing), bounded here by second differences with a
    factor 2 margin. Shrinking D_f by 3 % must exceed that bound by far."""
    height, width = 12, 16
    K = intrinsics(1, height, width, dtype=torch.float64)
    normal = torch.tensor([0.1, -0.15, 1.0], dtype=torch.float64)
    normal = normal / normal.norm()
    skew = torch.tensor([[0.0, -0.02, 0.01], [0.02, 0.0, -0.03], [-0.01, 0.03, 0.0]], dtype=torch.float64)
    T = identity(1, torch.float64)
    T[0, :3, :3] = torch.linalg.matrix_exp(skew)
    T[0, :3, 3] = torch.tensor([0.3, -0.1, 0.5], dtype=torch.float64)
    normal_f = T[0, :3, :3] @ normal
    depth_0 = plane_depth(normal, 8.0, K, height, width)
    depth_f = plane_depth(normal_f, 8.0 + float(normal_f @ T[0, :3, 3]), K, height, width)

    def bound(depth: torch.Tensor) -> float:
        d_uu = (depth[..., 2:] - 2 * depth[..., 1:-1] + depth[..., :-2]).abs().max()
        d_vv = (depth[..., 2:, :] - 2 * depth[..., 1:-1, :] + depth[..., :-2, :]).abs().max()
        return 2.0 * float(d_uu + d_vv) / 8

    inv_K = torch.linalg.inv(K)
    error_0, closer_0 = depth_consistency_error(depth_0, depth_f, torch.linalg.inv(T), K, inv_K, align_corners)
    error_f, closer_f = depth_consistency_error(depth_f, depth_0, T, K, inv_K, align_corners)
    assert error_0.max() <= bound(depth_0) and error_f.max() <= bound(depth_f)
    assert closer_0.any() and closer_f.any()
    shrunk, _ = depth_consistency_error(depth_0, 0.97 * depth_f, torch.linalg.inv(T), K, inv_K, align_corners)
    assert shrunk.mean() > 20 * bound(depth_0)


def test_points_behind_the_camera_are_invalid() -> None:
    """Moving every point 20 m backwards (z' = D_j - 20 < 0 for D_j <= 10) leaves nothing valid: zero error,
    empty mask, finite gradients."""
    depth_i = torch.full((1, 1, 4, 5), 8.0, requires_grad=True)
    depth_j = torch.full((1, 1, 4, 5), 6.0, requires_grad=True)
    T = identity(1)
    T[0, 2, 3] = -20.0
    K = intrinsics(1, 4, 5)
    error, closer = depth_consistency_error(depth_i, depth_j, T, K, torch.linalg.inv(K))
    assert not closer.any() and error.abs().max() == 0.0
    error.mean().backward()
    assert torch.isfinite(depth_i.grad).all() and torch.isfinite(depth_j.grad).all()


def test_gradients_reach_both_depths_and_both_poses() -> None:
    generator = torch.Generator().manual_seed(1)
    depth_0 = (5.0 + 5.0 * torch.rand(2, 1, 8, 10, generator=generator)).requires_grad_(True)
    depth_1 = (5.0 + 5.0 * torch.rand(2, 1, 8, 10, generator=generator)).requires_grad_(True)
    poses = translations_both_ways({1: [0.2, 0.0, 0.0]}, batch=2, requires_grad=True)
    batch, outputs = make_inputs({0: depth_0, 1: depth_1}, poses)
    DepthConsistencyLoss(frame_ids=(0, 1))(batch, outputs)["depth_consistency"].backward()
    for tensor in (depth_0, depth_1, *poses.values()):
        assert torch.isfinite(tensor.grad).all() and tensor.grad.abs().sum() > 0


def test_sources_and_directions_are_summed() -> None:
    """Two sources: the loss is weight * sum over f in (-1, 1) of both directions' mean errors."""
    generator = torch.Generator().manual_seed(2)
    depths = {f: 5.0 + 5.0 * torch.rand(1, 1, 6, 7, generator=generator) for f in (0, -1, 1)}
    poses = translations_both_ways({f: [0.1 * f, 0.0, 0.3 * f] for f in (-1, 1)}, batch=1)
    batch, outputs = make_inputs(depths, poses)
    loss = DepthConsistencyLoss(weight=0.5)(batch, outputs)["depth_consistency"]
    K, inv_K = batch[("K", 0)], batch[("inv_K", 0)]
    expected = sum(
        depth_consistency_error(depths[0], depths[f], poses[(f, 0)], K, inv_K)[0].mean()
        + depth_consistency_error(depths[f], depths[0], poses[(0, f)], K, inv_K)[0].mean()
        for f in (-1, 1)
    )
    assert loss.item() == pytest.approx(0.5 * expected.item(), rel=1e-6)
    assert expected.item() > 0


def test_bad_inputs_are_reported() -> None:
    K = intrinsics(1, 4, 5)
    with pytest.raises(ValueError, match="depth_consistency: depth_i and depth_j must be"):
        depth_consistency_error(torch.ones(1, 1, 4, 5), torch.ones(1, 1, 4, 6), identity(1), K, K)
    with pytest.raises(ValueError, match="depth_consistency: frame_ids must contain the target frame 0"):
        DepthConsistencyLoss(frame_ids=(-1, 1))
    batch, outputs = make_inputs({0: torch.ones(1, 1, 4, 5), 1: torch.ones(1, 1, 4, 5)}, {(0, 1): identity(1)})
    with pytest.raises(KeyError, match=r"depth_consistency: outputs has no key \('T', 1, 0\)"):
        DepthConsistencyLoss(frame_ids=(0, 1))(batch, outputs)


def test_half_precision_inputs_are_computed_in_float32() -> None:
    """Under bfloat16 autocast with bfloat16 inputs the loss equals the float32 loss of the rounded values."""
    generator = torch.Generator().manual_seed(3)
    depths = {f: 5.0 + 5.0 * torch.rand(1, 1, 6, 7, generator=generator) for f in (0, 1)}
    batch, outputs = make_inputs(depths, translations_both_ways({1: [0.2, 0.0, 0.0]}, batch=1))
    batch16 = {k: v.bfloat16() for k, v in batch.items()}
    outputs16 = {k: v.bfloat16() for k, v in outputs.items()}
    loss = DepthConsistencyLoss(frame_ids=(0, 1))
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        value = loss(batch16, outputs16)["depth_consistency"]
    reference = loss({k: v.float() for k, v in batch16.items()}, {k: v.float() for k, v in outputs16.items()})
    assert value.dtype == torch.float32
    assert value.item() == pytest.approx(reference["depth_consistency"].item(), rel=1e-6)
    assert value.item() > 0
