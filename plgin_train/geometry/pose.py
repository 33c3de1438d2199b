"""Rotations and rigid transforms as pure functions: axis-angle (Rodrigues), Euler angles, 4x4 transforms.

Direction convention (``plgin_train.schema``): a transform named ``("T", a, b)`` maps 3-D points expressed in
camera ``a``'s frame into camera ``b``'s frame, ``p_b = R p_a + t`` with ``T = [[R, t], [0, 1]]``. The
functions here only build and invert matrices; which frames a predicted transform relates is decided by the
network that predicts it and by how the losses use it, and is written in each function's docstring.

Every function accepts any number of leading batch dimensions ``...``; device and dtype follow the inputs.
"""

from __future__ import annotations

import torch
from torch import Tensor

from plgin_train.geometry.precision import float32_geometry

#: Added to the rotation angle before dividing the axis-angle vector by it (monodepth2's Rodrigues), so that
#: a zero vector gives the identity with finite gradients.
AXIS_ANGLE_EPS = 1e-7

_SAFE_DENOMINATOR = 1e-12


def _check_last_dims(tensor: Tensor, dims: tuple[int, ...], name: str) -> None:
    """Raise a ValueError naming ``name`` unless ``tensor`` ends with the dimensions ``dims``."""
    if tensor.dim() < len(dims) or tuple(tensor.shape[-len(dims) :]) != dims:
        expected = "(..., " + ", ".join(str(d) for d in dims) + ")"
        raise ValueError(f"{name} must have shape {expected}, got {tuple(tensor.shape)}")


def _matrix_from_rows(rows: list[list[Tensor]]) -> Tensor:
    """(..., 3, 3) matrix from nine (...,) entries given row by row."""
    return torch.stack([torch.stack(row, dim=-1) for row in rows], dim=-2)


@float32_geometry
def axis_angle_to_matrix(axis_angle: Tensor) -> Tensor:
    """Rotation matrix of an axis-angle vector by Rodrigues' formula (monodepth2's variant).

    ``angle = |v|``, ``axis = v / (angle + 1e-7)``,
    ``R = cos(angle) I + sin(angle) [axis]_x + (1 - cos(angle)) axis axis^T``.
    The rotation is counter-clockwise (right-handed) about ``axis``: ``(0, 0, pi/2)`` maps the x axis to y.

    The 1e-7 keeps a zero vector finite (it gives exactly the identity and a zero gradient rather than NaN).
    It also means the gradient at exactly ``v = 0`` is zero instead of the true derivative (the generator
    ``[dv]_x``), and the axis is shortened by the relative amount ``1e-7 / angle``: negligible at the angles
    pose networks predict (~1e-3), but a pose head whose rotation output is exactly zero receives no
    rotation gradient through this function.

    Args:
        axis_angle: (..., 3) rotation vector, angle in radians.

    Returns:
        (..., 3, 3) rotation matrix.
    """
    _check_last_dims(axis_angle, (3,), "axis_angle")
    angle = torch.linalg.vector_norm(axis_angle, dim=-1, keepdim=True)
    axis = axis_angle / (angle + AXIS_ANGLE_EPS)
    cos = torch.cos(angle)[..., 0]
    sin = torch.sin(angle)[..., 0]
    one_minus_cos = 1.0 - cos
    x, y, z = axis.unbind(dim=-1)
    return _matrix_from_rows(
        [
            [cos + x * x * one_minus_cos, x * y * one_minus_cos - z * sin, x * z * one_minus_cos + y * sin],
            [y * x * one_minus_cos + z * sin, cos + y * y * one_minus_cos, y * z * one_minus_cos - x * sin],
            [z * x * one_minus_cos - y * sin, z * y * one_minus_cos + x * sin, cos + z * z * one_minus_cos],
        ]
    )


@float32_geometry
def matrix_to_axis_angle(R: Tensor) -> Tensor:
    """Axis-angle vector of a rotation matrix, the inverse of ``axis_angle_to_matrix`` for angles in [0, pi).

    The angle is ``atan2(sin, cos)`` with ``cos = (trace(R) - 1) / 2`` and ``sin = |w|``, where
    ``w = vee(R - R^T) / 2 = sin(angle) axis``. Up to 90 degrees the vector is ``w * angle / sin`` (with the
    limit 1 of ``angle / sin`` at zero). Beyond, ``w`` loses precision as ``sin -> 0``, so the axis is read from
    the symmetric part ``(R + R^T) / 2 - cos I = (1 - cos) axis axis^T`` (its column with the largest
    diagonal entry), with the sign that agrees with ``w``. At exactly pi both signs are valid rotations.

    Args:
        R: (..., 3, 3) rotation matrix.

    Returns:
        (..., 3) rotation vector with norm in [0, pi].
    """
    _check_last_dims(R, (3, 3), "R")
    cos = ((R.diagonal(dim1=-2, dim2=-1).sum(dim=-1) - 1.0) / 2.0).clamp(-1.0, 1.0)
    w = 0.5 * torch.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], dim=-1
    )
    sin = torch.linalg.vector_norm(w, dim=-1)
    angle = torch.atan2(sin, cos)

    # The limit of angle / sin at zero is 1. The clamps here and below keep the branch that torch.where
    # discards finite (and its gradient zero rather than NaN).
    ratio = torch.where(sin > _SAFE_DENOMINATOR, angle / sin.clamp_min(_SAFE_DENOMINATOR), torch.ones_like(sin))
    small = w * ratio[..., None]

    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    outer = 0.5 * (R + R.transpose(-1, -2)) - cos[..., None, None] * eye
    diagonal = outer.diagonal(dim1=-2, dim2=-1)
    k = diagonal.argmax(dim=-1, keepdim=True)
    column = torch.take_along_dim(outer, k[..., None, :].expand(*outer.shape[:-1], 1), dim=-1)[..., 0]
    # column = (1 - cos) axis_k axis and its k-th entry is (1 - cos) axis_k^2, so this is axis * sign(axis_k).
    scale = torch.sqrt((torch.take_along_dim(diagonal, k, dim=-1)[..., 0] * (1.0 - cos)).clamp_min(_SAFE_DENOMINATOR))
    axis = column / scale[..., None]
    sign = torch.where((axis * w).sum(dim=-1) < 0, -torch.ones_like(cos), torch.ones_like(cos))
    large = axis * (sign * angle)[..., None]

    return torch.where((cos < 0)[..., None], large, small)


@float32_geometry
def euler_to_matrix(angles: Tensor) -> Tensor:
    """Rotation matrix ``R = Rx(rx) @ Ry(ry) @ Rz(rz)`` of Euler angles (Zhou et al.'s order).

    Each factor is a right-handed rotation about a fixed axis, e.g. ``Rz(a) = [[c, -s, 0], [s, c, 0], [0, 0, 1]]``.
    The product equals scipy's intrinsic ``Rotation.from_euler("XYZ", (rx, ry, rz))``:

    ``R = [[cy cz, -cy sz, sy],
           [cx sz + sx sy cz, cx cz - sx sy sz, -sx cy],
           [sx sz - cx sy cz, sx cz + cx sy sz, cx cy]]``.

    Args:
        angles: (..., 3) angles ``(rx, ry, rz)`` in radians.

    Returns:
        (..., 3, 3) rotation matrix.
    """
    _check_last_dims(angles, (3,), "angles")
    cx, cy, cz = torch.cos(angles).unbind(dim=-1)
    sx, sy, sz = torch.sin(angles).unbind(dim=-1)
    return _matrix_from_rows(
        [
            [cy * cz, -cy * sz, sy],
            [cx * sz + sx * sy * cz, cx * cz - sx * sy * sz, -sx * cy],
            [sx * sz - cx * sy * cz, sx * cz + cx * sy * sz, cx * cy],
        ]
    )


@float32_geometry
def matrix_to_euler(R: Tensor) -> Tensor:
    """Euler angles ``(rx, ry, rz)`` with ``R = Rx @ Ry @ Rz``, the inverse of ``euler_to_matrix``.

    From the entries of the product (see ``euler_to_matrix``): ``ry = atan2(R02, sqrt(R00^2 + R01^2))`` in
    [-pi/2, pi/2], ``rx = atan2(-R12, R22)``, ``rz = atan2(-R01, R00)``, both in (-pi, pi]. Exact away from
    gimbal lock (``|ry| = pi/2``, where only ``rx + rz`` or ``rx - rz`` is determined).

    Args:
        R: (..., 3, 3) rotation matrix.

    Returns:
        (..., 3) angles in radians.
    """
    _check_last_dims(R, (3, 3), "R")
    ry = torch.atan2(R[..., 0, 2], torch.sqrt(R[..., 0, 0] ** 2 + R[..., 0, 1] ** 2))
    rx = torch.atan2(-R[..., 1, 2], R[..., 2, 2])
    rz = torch.atan2(-R[..., 0, 1], R[..., 0, 0])
    return torch.stack([rx, ry, rz], dim=-1)


@float32_geometry
def make_transform(R: Tensor, t: Tensor) -> Tensor:
    """Homogeneous rigid transform ``[[R, t], [0, 0, 0, 1]]``, mapping ``p -> R p + t``.

    Args:
        R: (..., 3, 3) rotation.
        t: (..., 3) translation; the leading dimensions broadcast with those of ``R``.

    Returns:
        (..., 4, 4) transform.
    """
    _check_last_dims(R, (3, 3), "R")
    _check_last_dims(t, (3,), "t")
    batch = torch.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    top = torch.cat([R.expand(*batch, 3, 3), t.expand(*batch, 3)[..., None]], dim=-1)
    # the last row [0, 0, 0, 1] made on the device (a tensor from Python values would be a blocking host copy)
    bottom = torch.zeros(4, dtype=top.dtype, device=top.device)
    bottom[3] = 1.0
    bottom = bottom.expand(*batch, 1, 4)
    return torch.cat([top, bottom], dim=-2)


@float32_geometry
def invert_transform(T: Tensor) -> Tensor:
    """Exact inverse of a rigid transform, ``[[R^T, -R^T t], [0, 1]]``.

    The inverse of ``("T", a, b)`` is ``("T", b, a)``. Only the upper 3x4 block is read: the last row is
    assumed to be ``[0, 0, 0, 1]`` and ``R`` orthonormal (no general matrix inverse is taken).

    Args:
        T: (..., 4, 4) rigid transform.

    Returns:
        (..., 4, 4) inverse transform.
    """
    _check_last_dims(T, (4, 4), "T")
    R_inv = T[..., :3, :3].transpose(-1, -2)
    return make_transform(R_inv, -(R_inv @ T[..., :3, 3:])[..., 0])


@float32_geometry
def pose_vec_to_transform(axis_angle: Tensor, translation: Tensor, invert: bool = False) -> Tensor:
    """Transform of a monodepth2 pose prediction: ``M = T(t) @ R`` or, inverted, ``R^T @ T(-t)``.

    ``M = [[R, t], [0, 1]]`` with ``R = axis_angle_to_matrix(axis_angle)``; ``invert=True`` gives
    ``[[R^T, -R^T t], [0, 1]]``, the exact inverse of ``M``. A pose network fed the frames ``[a, b]`` in
    that order (a earlier) predicts ``M`` = ``("T", a, b)``, the map of camera-``a`` points into camera ``b``
    (that is how the photometric loss uses it for ``[0, +1]``); inverting gives ``("T", b, a)``.

    Args:
        axis_angle: (..., 3) rotation vector.
        translation: (..., 3) translation, same leading dimensions.
        invert: return the inverse transform.

    Returns:
        (..., 4, 4) transform.
    """
    _check_last_dims(translation, (3,), "translation")
    R = axis_angle_to_matrix(axis_angle)
    if not invert:
        return make_transform(R, translation)
    R_inv = R.transpose(-1, -2)
    return make_transform(R_inv, -(R_inv @ translation[..., None])[..., 0])


@float32_geometry
def euler_pose_vec_to_transform(vec: Tensor) -> Tensor:
    """Transform ``[[R, t], [0, 1]]`` of a Zhou et al. pose vector ``(tx, ty, tz, rx, ry, rz)``.

    ``R = Rx @ Ry @ Rz`` (``euler_to_matrix``). In Zhou et al. the pose of source ``f`` maps target-camera
    points into the source camera, i.e. the result is ``("T", 0, f)``.

    Args:
        vec: (..., 6) translation then Euler angles in radians.

    Returns:
        (..., 4, 4) transform.
    """
    _check_last_dims(vec, (6,), "vec")
    return make_transform(euler_to_matrix(vec[..., 3:]), vec[..., :3])
