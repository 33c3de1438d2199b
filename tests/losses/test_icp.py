"""Tests of the pure PyTorch ICP and vid2depth's ICP loss, including its gradient rule."""

from __future__ import annotations

import math

import pytest
import torch

import plgin_train.losses.icp as icp_module
from plgin_train.geometry.camera import backproject
from plgin_train.geometry.pose import euler_pose_vec_to_transform, invert_transform, make_transform
from plgin_train.losses import LOSSES
from plgin_train.losses.icp import (
    ICPLoss,
    adjacent_pairs,
    ego_motion_vector,
    icp,
    icp_consistency,
    nearest_neighbours,
    rigid_fit,
    vid2depth_transform_vector,
)
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS
from tests.losses.conftest import ROT_Z_90, intrinsics, make_inputs, random_depth


def random_cloud(batch: int, points: int, seed: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Points in a 2 m cube centred 5 m in front of the camera."""
    generator = torch.Generator().manual_seed(seed)
    cloud = torch.rand(batch, points, 3, generator=generator, dtype=dtype) * 2 - 1
    cloud[..., 2] += 5.0
    return cloud


def hat(w: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) skew matrix [w]_x."""
    zero = torch.zeros_like(w[:, 0])
    return torch.stack(
        [
            torch.stack([zero, -w[:, 2], w[:, 1]], 1),
            torch.stack([w[:, 2], zero, -w[:, 0]], 1),
            torch.stack([-w[:, 1], w[:, 0], zero], 1),
        ],
        1,
    )


def known_motion(dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(2, 4, 4) small rigid motions: ~3 degrees and up to 10 cm; exp([w]_x) is a rotation to rounding."""
    rotation = torch.linalg.matrix_exp(hat(torch.tensor([[0.02, -0.03, 0.04], [0.0, 0.05, 0.0]], dtype=dtype)))
    translation = torch.tensor([[0.05, -0.03, 0.08], [0.1, 0.0, 0.0]], dtype=dtype)
    return make_transform(rotation, translation)


def apply(T: torch.Tensor, cloud: torch.Tensor) -> torch.Tensor:
    return cloud @ T[:, :3, :3].transpose(1, 2) + T[:, :3, 3].unsqueeze(1)


def test_recovers_a_known_rigid_motion() -> None:
    """target = T source (shuffled): with a 3 degree / 10 cm motion on a cloud with ~30 cm spacing the nearest
    neighbours become exact after a few iterations, so ICP returns T and zero residuals (float32 rounding)."""
    source = random_cloud(2, 300, seed=0)
    T = known_motion()
    target = apply(T, source)[:, torch.randperm(300, generator=torch.Generator().manual_seed(1))]
    transform, residual = icp(source, target, n_iters=10)
    assert transform.dtype == torch.float32 and residual.shape == (2, 300, 3)
    torch.testing.assert_close(transform, T, rtol=0.0, atol=1e-5)
    assert residual.abs().max() < 1e-5


def test_identical_clouds_give_identity_and_zero_residual() -> None:
    cloud = random_cloud(3, 100, seed=2, dtype=torch.float64)
    transform, residual = icp(cloud, cloud.clone(), n_iters=5)
    torch.testing.assert_close(transform, torch.eye(4, dtype=torch.float64).expand(3, 4, 4), rtol=0.0, atol=1e-12)
    assert residual.abs().max() < 1e-12
    assert vid2depth_transform_vector(transform).abs().max() < 1e-12


def test_distance_threshold_drops_an_outlier() -> None:
    """An extra source point 100 m away has no target counterpart. With max_distance = 0.5 m it is unmatched:
    excluded from the fit (T recovered) and its residual is zero. Without a limit (vid2depth) it is matched
    to some target point, biases the fit, and has a large residual."""
    source = random_cloud(1, 200, seed=3, dtype=torch.float64)
    T = known_motion(torch.float64)[:1]
    target = apply(T, source)
    with_outlier = torch.cat([source, torch.full((1, 1, 3), 100.0, dtype=torch.float64)], dim=1)
    transform, residual = icp(with_outlier, target, n_iters=10, max_distance=0.5)
    torch.testing.assert_close(transform, T, rtol=0.0, atol=1e-10)
    assert residual[0, -1].abs().max() == 0.0
    transform, residual = icp(with_outlier, target, n_iters=10)
    assert (transform - T).abs().max() > 1e-2
    assert residual[0, -1].abs().max() > 10.0


def test_rigid_fit_is_a_rotation_and_ignores_zero_weights() -> None:
    """Kabsch on a mirrored copy must still return det(R) = +1 (the reflection fix); a corrupted pair with
    weight 0 does not affect an otherwise exact fit; fewer than 3 weighted pairs are flagged invalid."""
    source = random_cloud(1, 50, seed=4, dtype=torch.float64)
    mirrored = source * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    transform, valid = rigid_fit(source, mirrored, torch.ones(1, 50, dtype=torch.float64))
    assert valid.item()
    assert torch.linalg.det(transform[:, :3, :3]).item() == pytest.approx(1.0, abs=1e-12)

    T = known_motion(torch.float64)[:1]
    target = apply(T, source)
    target[0, 7] += 3.0
    weights = torch.ones(1, 50, dtype=torch.float64)
    weights[0, 7] = 0.0
    transform, _ = rigid_fit(source, target, weights)
    torch.testing.assert_close(transform, T, rtol=0.0, atol=1e-12)

    weights = torch.zeros(1, 50, dtype=torch.float64)
    weights[0, :2] = 1.0
    assert not rigid_fit(source, target, weights)[1].item()


def test_too_few_matches_keep_the_identity() -> None:
    """With a threshold below every distance nothing matches: identity transform and zero residuals."""
    source = random_cloud(1, 20, seed=5)
    transform, residual = icp(source, source + 1.0, n_iters=3, max_distance=0.1)
    torch.testing.assert_close(transform, torch.eye(4).expand(1, 4, 4))
    assert residual.abs().max() == 0.0


@pytest.mark.parametrize("search", ["kdtree", "brute_force"])
def test_nearest_neighbours_match_a_plain_argmin(monkeypatch: pytest.MonkeyPatch, search: str) -> None:
    """Both searches (the k-d tree, and the brute force with a tiny block size that forces many chunks) equal a
    plain argmin over all pairs."""
    monkeypatch.setattr(icp_module, "_NN_BLOCK_ELEMENTS", 64)
    if search == "brute_force":
        monkeypatch.setattr(icp_module, "cKDTree", None)
    points = random_cloud(2, 37, seed=6, dtype=torch.float64)
    reference = random_cloud(2, 23, seed=7, dtype=torch.float64)
    index, distance = nearest_neighbours(points, reference)
    brute = ((points[:, :, None, :] - reference[:, None, :, :]) ** 2).sum(-1)
    torch.testing.assert_close(index, brute.argmin(dim=2))
    torch.testing.assert_close(distance, brute.min(dim=2).values)


def test_transform_vectors_by_hand() -> None:
    """A rotation by a about z with translation (1, 2, 3): vid2depth's decomposition gives (1, 2, 3, 0, 0, a).
    A rotation by b about y: R20 = -sin b, R21 = 0, R22 = cos b, so ry = atan2(sin b, |cos b|) = b.
    ego_motion_vector inverts PoseExpNet's pose vector (R = Rx Ry Rz) exactly."""
    a, b = 0.3, -0.2
    R_z = torch.tensor([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    T = make_transform(R_z[None].double(), torch.tensor([[1.0, 2.0, 3.0]], dtype=torch.float64))
    torch.testing.assert_close(
        vid2depth_transform_vector(T), torch.tensor([[1.0, 2.0, 3.0, 0.0, 0.0, a]], dtype=torch.float64)
    )
    R_y = torch.tensor([[math.cos(b), 0.0, math.sin(b)], [0.0, 1.0, 0.0], [-math.sin(b), 0.0, math.cos(b)]])
    T = make_transform(R_y[None].double(), torch.zeros(1, 3, dtype=torch.float64))
    torch.testing.assert_close(vid2depth_transform_vector(T)[0, 3:], torch.tensor([0.0, b, 0.0], dtype=torch.float64))
    vec = torch.tensor([[0.1, -0.2, 0.3, 0.05, -0.04, 0.03]], dtype=torch.float64)
    torch.testing.assert_close(ego_motion_vector(euler_pose_vec_to_transform(vec)), vec, rtol=0.0, atol=1e-15)


def pair_inputs(seed: int):
    """Depth of frame 0 (leaf), its cloud Q_0, the source cloud Q_1 = T Q_0 (a leaf), and an ego-motion built
    from a leaf 6-vector (PoseExpNet's parameters) a little off T, so that ICP has a correction to find."""
    depth_0 = random_depth(2, 6, 8, seed).double().requires_grad_(True)
    inv_K = torch.linalg.inv(intrinsics(2, 6, 8)).double()
    T = known_motion(torch.float64)
    cloud_0 = backproject(depth_0, inv_K).flatten(2).transpose(1, 2)
    cloud_1 = apply(T, cloud_0.detach()).requires_grad_(True)
    off = torch.tensor(
        [[0.01, -0.02, 0.015, 0.02, 0.01, -0.03], [-0.01, 0.0, 0.02, 0.0, -0.02, 0.01]], dtype=torch.float64
    )
    vec = (ego_motion_vector(T) + off).requires_grad_(True)
    return depth_0, cloud_0, cloud_1, vec, euler_pose_vec_to_transform(vec)


def test_transform_term_gradient_is_minus_its_sign_on_the_pose_vector() -> None:
    """vid2depth: grad(ego-motion 6-vector) = -grad(T') = -sign(T') / (6 B) = -sign / 12 on the network's pose
    vector; the value is mean|T'|; the depths and the source cloud get nothing from this term."""
    depth_0, cloud_0, cloud_1, vec, ego = pair_inputs(seed=8)
    transform_term, _ = icp_consistency(cloud_0, cloud_1, ego, n_iters=10)
    correction, _ = icp(apply(ego.detach(), cloud_0.detach()), cloud_1.detach(), n_iters=10)
    xi = vid2depth_transform_vector(correction)
    assert xi.abs().min() > 1e-4  # every component is off, so every sign is defined
    assert transform_term.item() == pytest.approx(xi.abs().mean().item(), rel=1e-12)
    transform_term.backward()
    torch.testing.assert_close(vec.grad, -torch.sign(xi) / 12, rtol=0.0, atol=1e-12)
    assert depth_0.grad is None and cloud_1.grad is None


def test_residual_term_gradient_goes_to_the_unmoved_target_cloud_with_identity_jacobian() -> None:
    """vid2depth: grad(un-moved cloud) = -grad(r) = -sign(r) / (3 B N), with no rotation applied; the
    ego-motion and the source cloud get nothing from this term."""
    _, cloud_0, cloud_1, vec, ego = pair_inputs(seed=9)
    cloud_0 = cloud_0.detach().requires_grad_(True)
    noise = 0.01 * torch.randn(cloud_1.shape, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    noisy_1 = cloud_1 + noise
    _, residual_term = icp_consistency(cloud_0, noisy_1, ego, n_iters=10)
    _, residual = icp(apply(ego.detach(), cloud_0.detach()), noisy_1.detach(), n_iters=10)
    assert residual_term.item() == pytest.approx(residual.abs().mean().item(), rel=1e-12)
    residual_term.backward()
    torch.testing.assert_close(cloud_0.grad, -torch.sign(residual) / residual.numel(), rtol=0.0, atol=1e-15)
    assert vec.grad is None and cloud_1.grad is None


def test_adjacent_pairs_are_both_directions_of_neighbours() -> None:
    """vid2depth's loops over (source i, target j) with |i - j| = 1: 4 ordered pairs for 3 frames, 8 for 5."""
    assert adjacent_pairs((0, -1, 1)) == [(-1, 0), (0, -1), (0, 1), (1, 0)]
    assert adjacent_pairs((0, -2, -1, 1, 2)) == [(-2, -1), (-1, -2), (-1, 0), (0, -1), (0, 1), (1, 0), (1, 2), (2, 1)]
    assert adjacent_pairs((0, 1)) == [(0, 1), (1, 0)]


def test_registered_with_needs() -> None:
    assert LOSSES.get("icp") is ICPLoss
    assert ICPLoss.needs == {DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS}
    assert (ICPLoss().n_c, ICPLoss().n_r) == (1, 1)  # vid2depth's density: every pixel


def test_loss_vanishes_under_the_true_motion_and_not_with_the_wrong_direction() -> None:
    """Camera 1 is camera 0 rotated by +90 degrees about the optical axis (("T", 0, 1) = R), square 8 x 8
    image, principal point 3.5: D_1[i, j] = D_0[7 - j, i] and R Q_0 is Q_1 up to order (see test_wcl), so
    ICP finds the identity and zero residuals in both directions (("T", 1, 0) = R^T). Swapping the two
    transforms leaves the clouds 180 degrees apart, which ICP (a local method) cannot undo: it stops with a
    large correction or large residuals (unweighted loss of metres, against < 1e-6)."""
    depth_0 = random_depth(2, 8, 8, seed=11)
    depth_1 = depth_0.flip(-2).transpose(-2, -1)
    rotation = ROT_Z_90.expand(2, 4, 4).clone()
    loss = ICPLoss(weight=1.0, frame_ids=(0, 1), scales=(0,))
    poses = {(0, 1): rotation, (1, 0): rotation.transpose(1, 2)}
    batch, outputs = make_inputs({0: depth_0, 1: depth_1}, poses)
    assert loss(batch, outputs)["icp"].item() < 1e-6
    swapped = {(0, 1): rotation.transpose(1, 2), (1, 0): rotation}
    batch, outputs = make_inputs({0: depth_0, 1: depth_1}, swapped)
    assert loss(batch, outputs)["icp"].item() > 0.1


def three_frame_inputs(seed: int) -> tuple[dict, dict, dict]:
    """Two scales of random depths for frames -1, 0, 1 and translations ("T", 0, f) with their inverses."""
    poses = {}
    for f in (-1, 1):
        T = torch.eye(4, dtype=torch.float64).expand(1, 4, 4).clone()
        T[:, :3, 3] = torch.tensor([0.03 * f, 0.0, 0.1 * f], dtype=torch.float64)
        poses[(0, f)], poses[(f, 0)] = T, invert_transform(T)
    batch, outputs = {}, {("T", a, b): T for (a, b), T in poses.items()}
    for s, (height, width) in enumerate([(6, 8), (3, 4)]):
        depths = {f: random_depth(1, height, width, seed=seed + 3 * s + f).double() for f in (-1, 0, 1)}
        scale_batch, scale_outputs = make_inputs(depths, {}, scale=s)
        batch.update(scale_batch)
        outputs.update(scale_outputs)
    return batch, outputs, poses


def test_loss_value_matches_direct_terms_over_scales_and_pairs() -> None:
    """weight * sum_s (1/2^s) sum over the 4 ordered pairs (target j, source i) of the two terms of
    icp_consistency(Q_j, Q_i, ("T", j, i)) on the full clouds, two scales."""
    batch, outputs, poses = three_frame_inputs(seed=20)
    value = ICPLoss(weight=0.1, scales=(0, 1))(batch, outputs)["icp"]
    expected = 0.0
    for s in (0, 1):
        inv_K = batch[("inv_K", s)]
        clouds = {f: backproject(outputs[("depth", f, s)], inv_K).flatten(2).transpose(1, 2) for f in (-1, 0, 1)}
        for target, source in [(-1, 0), (0, -1), (0, 1), (1, 0)]:
            terms = icp_consistency(clouds[target], clouds[source], poses[(target, source)], n_iters=10)
            expected += (terms[0] + terms[1]).item() / 2**s
    assert value.item() == pytest.approx(0.1 * expected, rel=1e-9)


def test_every_frame_depth_and_every_pose_gets_a_gradient() -> None:
    """With all ordered pairs each frame is a target once or twice, so all three depths get a gradient, and
    each transform gets the transform term's."""
    batch, outputs, _ = three_frame_inputs(seed=30)
    leaves = []
    for key in list(outputs):
        if key[0] in ("depth", "T"):
            outputs[key] = outputs[key].clone().requires_grad_(True)
            leaves.append(key)
    ICPLoss(scales=(0, 1))(batch, outputs)["icp"].backward()
    for key in leaves:
        assert torch.isfinite(outputs[key].grad).all() and outputs[key].grad.abs().sum() > 0, key


def test_pairs_without_frame_zero_compose_through_it() -> None:
    """For frames (-2, -1, 0, 1, 2) the pair (target -1, source -2) uses ("T", 0, -2) @ ("T", -1, 0): the same
    value as when that product is given as ("T", -1, -2)."""
    depths = {f: random_depth(1, 6, 8, seed=40 + f).double() for f in (-2, -1, 0, 1, 2)}
    poses = {}
    for f in (-2, -1, 1, 2):
        T = torch.eye(4, dtype=torch.float64)[None].clone()
        T[:, :3, 3] = torch.tensor([0.02 * f, 0.01, 0.05 * f], dtype=torch.float64)
        poses[(0, f)], poses[(f, 0)] = T, invert_transform(T)
    loss = ICPLoss(n_iters=3, frame_ids=(0, -2, -1, 1, 2), scales=(0,))
    batch, outputs = make_inputs(depths, poses)
    composed = loss(batch, outputs)["icp"]
    for a, b in [(-2, -1), (-1, -2), (1, 2), (2, 1)]:
        poses[(a, b)] = poses[(0, b)] @ poses[(a, 0)]
    batch, outputs = make_inputs(depths, poses)
    assert composed.item() == pytest.approx(loss(batch, outputs)["icp"].item(), rel=1e-12)


def test_bad_arguments_are_reported() -> None:
    cloud = torch.zeros(1, 4, 3)
    with pytest.raises(ValueError, match=r"icp: source must have shape \(B, N, 3\)"):
        icp(cloud[0], cloud)
    with pytest.raises(ValueError, match="icp: source and target batch sizes differ"):
        icp(cloud, torch.zeros(2, 4, 3))
    with pytest.raises(ValueError, match="icp: max_distance must be positive"):
        icp(cloud, cloud, max_distance=0.0)
    with pytest.raises(ValueError, match="icp: frame_ids must contain the target frame 0"):
        ICPLoss(frame_ids=(1, 2))
    with pytest.raises(ValueError, match="icp: grid intervals"):
        ICPLoss(n_r=0)
    depth = torch.ones(1, 1, 4, 4)
    batch, outputs = make_inputs({0: depth}, {(0, 1): torch.eye(4)[None]})
    with pytest.raises(KeyError, match=r"icp: outputs has no key \('depth', 1, 0\)"):
        ICPLoss(frame_ids=(0, 1), scales=(0,))(batch, outputs)


def test_half_precision_inputs_are_computed_in_float32() -> None:
    """Under bfloat16 autocast with bfloat16 inputs the loss equals the float32 loss of the rounded values."""
    depth_0 = random_depth(1, 6, 8, seed=13)
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = 0.1
    batch, outputs = make_inputs({0: depth_0, 1: 1.02 * depth_0}, {(0, 1): T, (1, 0): invert_transform(T)})
    batch16 = {k: v.bfloat16() for k, v in batch.items()}
    outputs16 = {k: v.bfloat16() for k, v in outputs.items()}
    loss = ICPLoss(frame_ids=(0, 1), scales=(0,))
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        value = loss(batch16, outputs16)["icp"]
    reference = loss({k: v.float() for k, v in batch16.items()}, {k: v.float() for k, v in outputs16.items()})["icp"]
    assert value.dtype == torch.float32
    assert value.item() == pytest.approx(reference.item(), rel=1e-6)
