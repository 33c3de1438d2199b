"""Tests of plgin_train.geometry.pose against scipy's rotations and hand-built matrices."""

from __future__ import annotations

import math

import pytest
import torch
from scipy.spatial.transform import Rotation

from plgin_train.geometry.pose import (
    AXIS_ANGLE_EPS,
    axis_angle_to_matrix,
    euler_pose_vec_to_transform,
    euler_to_matrix,
    invert_transform,
    make_transform,
    matrix_to_axis_angle,
    matrix_to_euler,
    pose_vec_to_transform,
)

DOUBLE = torch.float64


def random_rotvecs(n: int, max_angle: float, seed: int = 0) -> torch.Tensor:
    """(n, 3) rotation vectors with random unit axes and angles uniform in (0, max_angle)."""
    generator = torch.Generator().manual_seed(seed)
    axes = torch.randn(n, 3, generator=generator, dtype=DOUBLE)
    axes = axes / axes.norm(dim=-1, keepdim=True)
    return axes * torch.rand(n, 1, generator=generator, dtype=DOUBLE) * max_angle


def hand_rotation(axis: str, angle: float) -> torch.Tensor:
    """Right-handed rotation about one coordinate axis, written out entry by entry."""
    c, s = math.cos(angle), math.sin(angle)
    rows = {
        "x": [[1, 0, 0], [0, c, -s], [0, s, c]],
        "y": [[c, 0, s], [0, 1, 0], [-s, 0, c]],
        "z": [[c, -s, 0], [s, c, 0], [0, 0, 1]],
    }[axis]
    return torch.tensor(rows, dtype=DOUBLE)


def test_rodrigues_matches_scipy() -> None:
    """R(v) equals scipy's Rotation.from_rotvec(v), up to the effect of the 1e-7 added to the angle.

    The axis is shortened by the factor angle / (angle + eps); that perturbs the sin term by at most eps and
    the (1 - cos) term by at most 2 (1 - cos) eps / angle <= angle eps, so every entry is within
    (1 + pi) eps ~ 4.2e-7 of the exact rotation.
    """
    v = random_rotvecs(500, math.pi - 1e-3)
    expected = torch.from_numpy(Rotation.from_rotvec(v.numpy()).as_matrix())
    assert torch.allclose(axis_angle_to_matrix(v), expected, rtol=0, atol=(1 + math.pi) * AXIS_ANGLE_EPS)


def test_quarter_turn_about_z_maps_x_to_y() -> None:
    """A right-handed 90-degree rotation about z takes (1, 0, 0) to (0, 1, 0) and (0, 1, 0) to (-1, 0, 0)."""
    R = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2], dtype=DOUBLE))
    x, y = torch.eye(3, dtype=DOUBLE)[:2]
    assert torch.allclose(R @ x, y, rtol=0, atol=1e-7)
    assert torch.allclose(R @ y, -x, rtol=0, atol=1e-7)


def test_zero_rotation_is_identity_with_any_batch_shape() -> None:
    """A zero vector gives the identity exactly (axis 0 / eps = 0, cos 0 = 1); leading dimensions are kept."""
    R = axis_angle_to_matrix(torch.zeros(2, 5, 3))
    assert R.shape == (2, 5, 3, 3)
    assert R.dtype == torch.float32
    assert torch.equal(R, torch.eye(3).expand(2, 5, 3, 3))


def test_rotation_is_orthonormal_with_unit_determinant() -> None:
    """R^T R = I and det R = 1 up to the eps, for pose-network-sized angles (< 0.05).

    The axis has length 1 - d with d = eps / angle, so R^T R = (1 - 2 d sin^2) I - 2 d (1 - cos)^2 a a^T
    (expand the Rodrigues product with [a]^2 = a a^T - |a|^2 I): off the identity by at most 2 eps angle,
    i.e. 1e-8 here, and det R = 1 - O(2 eps angle) likewise.
    """
    v = random_rotvecs(100, 0.05, seed=1)
    R = axis_angle_to_matrix(v)
    eye = torch.eye(3, dtype=DOUBLE).expand_as(R)
    bound = 2 * AXIS_ANGLE_EPS * 0.05
    assert torch.allclose(R.transpose(-1, -2) @ R, eye, rtol=0, atol=bound)
    assert torch.allclose(torch.linalg.det(R), torch.ones(100, dtype=DOUBLE), rtol=0, atol=3 * bound)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.5, math.pi / 2, 2.5, math.pi - 1e-3, math.pi - 1e-6])
def test_matrix_to_axis_angle_matches_scipy(angle: float) -> None:
    """On scipy's exact matrices the inverse returns scipy's rotation vector, including near 0 and near pi."""
    direction = torch.tensor([0.3, -0.5, 0.8], dtype=DOUBLE)
    v = (direction / direction.norm() * angle)[None]
    R = torch.from_numpy(Rotation.from_rotvec(v.numpy()).as_matrix())
    assert torch.allclose(matrix_to_axis_angle(R), v, rtol=0, atol=1e-9)


def test_axis_angle_round_trip() -> None:
    """matrix_to_axis_angle(axis_angle_to_matrix(v)) = v for angles in [0, pi), within the eps effect."""
    v = torch.cat([random_rotvecs(300, math.pi - 1e-2, seed=2), torch.zeros(1, 3, dtype=DOUBLE)])
    assert torch.allclose(matrix_to_axis_angle(axis_angle_to_matrix(v)), v, rtol=0, atol=1e-6)


def test_euler_is_rx_ry_rz_and_matches_scipy_intrinsic_xyz() -> None:
    """R = Rx(rx) Ry(ry) Rz(rz), hand-multiplied here, equals scipy's intrinsic 'XYZ' Euler rotation."""
    angles = torch.tensor([[0.3, -0.7, 1.1], [-2.0, 0.4, -0.2]], dtype=DOUBLE)
    R = euler_to_matrix(angles)
    for row, (rx, ry, rz) in zip(R, angles.tolist()):
        hand = hand_rotation("x", rx) @ hand_rotation("y", ry) @ hand_rotation("z", rz)
        assert torch.allclose(row, hand, rtol=0, atol=1e-12)
    scipy = torch.from_numpy(Rotation.from_euler("XYZ", angles.numpy()).as_matrix())
    assert torch.allclose(R, scipy, rtol=0, atol=1e-12)


def test_euler_round_trip_away_from_gimbal_lock() -> None:
    """matrix_to_euler inverts euler_to_matrix for rx, rz in (-pi, pi) and |ry| < pi/2."""
    generator = torch.Generator().manual_seed(3)
    angles = (torch.rand(200, 3, generator=generator, dtype=DOUBLE) * 2 - 1) * torch.tensor(
        [math.pi - 1e-3, math.pi / 2 - 1e-2, math.pi - 1e-3], dtype=DOUBLE
    )
    assert torch.allclose(matrix_to_euler(euler_to_matrix(angles)), angles, rtol=0, atol=1e-10)


def test_make_transform_maps_points_and_broadcasts() -> None:
    """[R | t] applied to a homogeneous point p gives R p + t; a single R broadcasts over a batch of t."""
    R = hand_rotation("z", math.pi / 2)
    t = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, -1.0]], dtype=DOUBLE)
    T = make_transform(R, t)
    assert T.shape == (2, 4, 4)
    p = torch.tensor([1.0, 0.0, 0.0, 1.0], dtype=DOUBLE)
    # R maps x to y, so R p + t = (0, 1, 0) + t.
    assert torch.allclose(T[0] @ p, torch.tensor([1.0, 3.0, 3.0, 1.0], dtype=DOUBLE), rtol=0, atol=1e-12)
    assert torch.allclose(T[1] @ p, torch.tensor([0.0, 1.0, -1.0, 1.0], dtype=DOUBLE), rtol=0, atol=1e-12)


def test_invert_transform_is_exact_inverse() -> None:
    """invert_transform(T) @ T = T @ invert_transform(T) = I for random rigid transforms."""
    R = torch.from_numpy(Rotation.from_rotvec(random_rotvecs(20, 3.0, seed=4).numpy()).as_matrix())
    t = torch.randn(20, 3, generator=torch.Generator().manual_seed(5), dtype=DOUBLE)
    T = make_transform(R, t)
    eye = torch.eye(4, dtype=DOUBLE).expand(20, 4, 4)
    assert torch.allclose(invert_transform(T) @ T, eye, rtol=0, atol=1e-12)
    assert torch.allclose(T @ invert_transform(T), eye, rtol=0, atol=1e-12)
    assert torch.allclose(invert_transform(T), torch.linalg.inv(T), rtol=0, atol=1e-12)


def test_pose_vec_to_transform_and_its_inverse() -> None:
    """M = T(t) R = [R | t]; invert=True gives R^T T(-t) = [R^T | -R^T t], which equals invert_transform(M).

    It is the exact inverse of M up to the non-orthonormality the 1e-7 introduces: with the axis shortened
    to length 1 - d (d = eps / angle), R^T R = (1 - 2 d sin^2) I - 2 d (1 - cos)^2 a a^T, off the identity by at
    most 2 eps angle <= 2 eps here (angles < 1), which the translation scales by up to |t|.
    """
    v = random_rotvecs(10, 1.0, seed=6)
    t = torch.randn(10, 3, generator=torch.Generator().manual_seed(7), dtype=DOUBLE)
    M = pose_vec_to_transform(v, t)
    R = axis_angle_to_matrix(v)
    translation_matrix = make_transform(torch.eye(3, dtype=DOUBLE), t)
    rotation_matrix = make_transform(R, torch.zeros(3, dtype=DOUBLE))
    assert torch.allclose(M, translation_matrix @ rotation_matrix, rtol=0, atol=1e-12)

    inverse = pose_vec_to_transform(v, t, invert=True)
    reversed_product = rotation_matrix.transpose(-1, -2) @ make_transform(torch.eye(3, dtype=DOUBLE), -t)
    assert torch.allclose(inverse, reversed_product, rtol=0, atol=1e-12)
    assert torch.allclose(inverse, invert_transform(M), rtol=0, atol=1e-12)
    bound = 2 * AXIS_ANGLE_EPS * (1 + t.abs().sum(dim=-1).max())
    assert torch.allclose(inverse @ M, torch.eye(4, dtype=DOUBLE).expand(10, 4, 4), rtol=0, atol=float(bound))


def test_euler_pose_vec_to_transform_layout() -> None:
    """(tx, ty, tz, rx, ry, rz) -> [Rx Ry Rz | t]: a quarter turn about z plus (1, 2, 3) sends x to (1, 3, 3)."""
    vec = torch.tensor([1.0, 2.0, 3.0, 0.0, 0.0, math.pi / 2], dtype=DOUBLE)
    T = euler_pose_vec_to_transform(vec)
    mapped = T @ torch.tensor([1.0, 0.0, 0.0, 1.0], dtype=DOUBLE)
    assert torch.allclose(mapped, torch.tensor([1.0, 3.0, 3.0, 1.0], dtype=DOUBLE), rtol=0, atol=1e-12)
    general = torch.tensor([[0.1, -0.2, 0.3, 0.4, -0.5, 0.6]], dtype=DOUBLE)
    expected = make_transform(euler_to_matrix(general[:, 3:]), general[:, :3])
    assert torch.equal(euler_pose_vec_to_transform(general), expected)


def test_gradient_is_finite_at_zero_rotation() -> None:
    """The 1e-7 keeps the backward pass finite at v = 0 (a plain v / |v| would give 0 / 0 = NaN)."""
    v = torch.zeros(4, 3, requires_grad=True)
    t = torch.zeros(4, 3, requires_grad=True)
    pose_vec_to_transform(v, t, invert=True).square().sum().backward()
    assert torch.isfinite(v.grad).all()
    assert torch.isfinite(t.grad).all()


def test_gradcheck_float64() -> None:
    """Analytic and finite-difference gradients agree on a tiny float64 case of every differentiable map."""
    v = torch.tensor([[0.3, -0.2, 0.5], [0.01, 0.02, -0.03]], dtype=DOUBLE, requires_grad=True)
    t = torch.tensor([[1.0, -2.0, 0.5], [0.1, 0.0, 0.2]], dtype=DOUBLE, requires_grad=True)
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (v,))
    assert torch.autograd.gradcheck(lambda a, b: pose_vec_to_transform(a, b, invert=True), (v, t))
    assert torch.autograd.gradcheck(euler_to_matrix, (v,))
    assert torch.autograd.gradcheck(invert_transform, (pose_vec_to_transform(v, t).detach().requires_grad_(),))
    R = axis_angle_to_matrix(v).detach().requires_grad_()
    assert torch.autograd.gradcheck(matrix_to_axis_angle, (R,))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: axis_angle_to_matrix(torch.zeros(2, 4)), r"axis_angle must have shape \(\.\.\., 3\), got \(2, 4\)"),
        (lambda: matrix_to_axis_angle(torch.zeros(3, 4)), r"R must have shape \(\.\.\., 3, 3\)"),
        (lambda: euler_pose_vec_to_transform(torch.zeros(5)), r"vec must have shape \(\.\.\., 6\)"),
        (lambda: invert_transform(torch.zeros(2, 3, 4)), r"T must have shape \(\.\.\., 4, 4\)"),
        (lambda: pose_vec_to_transform(torch.zeros(3), torch.zeros(2)), r"translation must have shape"),
    ],
)
def test_bad_shapes_are_reported(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()
