"""Pinhole camera geometry as pure functions: back-projection, rigid transforms, projection, warping.

Chained explicitly, the functions give the inverse warp of the view-synthesis losses::

    points_t = backproject(depth_t, inv_K)            # target camera frame
    points_s = transform_points(T_target_to_source, points_t)
    pixels_s, z_s = project(points_s, K)
    grid = pixels_to_grid(pixels_s, H_s, W_s, align_corners)
    warped = grid_sample(source, grid, align_corners=align_corners)

Pixel convention: pixel ``(u, v)`` (column, row) has its **centre at integer coordinates**, so the top-left
pixel centre is ``(0, 0)`` and the image spans ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``. The intrinsics ``K``
are expressed in that convention (principal point ``(W - 1) / 2`` for a centred one).

``align_corners`` chooses how those pixel coordinates are normalised for ``torch.nn.functional.grid_sample``;
both choices are exact (sampling at integer coordinates returns the pixel value) as long as the same flag is
given to ``pixels_to_grid`` and ``grid_sample``, which ``warp_image`` guarantees:

* ``align_corners=True``: ``x_n = 2 u / (W - 1) - 1``; grid ``-1`` / ``+1`` are the centres of the first / last
  pixels. This is what the configs use. monodepth2 normalises this way but then calls ``grid_sample`` with the
  default ``align_corners=False``, which samples pixel ``u W / (W - 1) - 0.5`` instead of ``u`` (half a pixel off);
  re-implementers pass ``True`` so that the sample of pixel ``u`` is pixel ``u``. That mismatch is deliberately
  not reproduced.
* ``align_corners=False``: ``x_n = (2 u + 1) / W - 1``; grid ``-1`` / ``+1`` are the outer image edges.

Non-finite input: ``warp_image`` raises :class:`NonFiniteGridError` (naming the non-finite inputs) rather than
sample with a NaN grid, because ``grid_sample`` with ``padding_mode="border"`` on the CPU maps NaN
coordinates to finite samples (the loss looks finite) and its backward then crashes the process (PyTorch's
open bug with border padding and NaN grids). The trainer treats the error as a non-finite step. Off the CPU the
test would cost a host sync per warp, so there the samples with a NaN grid get a NaN warp instead (``check_grid``).

Precision: every function runs in float32 (or the inputs' float64) with autocast disabled
(``plgin_train.geometry.precision``), so mixed-precision training never projects in bfloat16 or float16.

Intrinsics may be given as ``(B, 3, 3)`` or as the ``(B, 4, 4)`` homogeneous form of the batch schema; only the
upper-left 3x3 block is used (the 4x4 form is ``[[K3, 0], [0, 1]]``). Every function works for any batch size,
and device and dtype follow the inputs.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from plgin_train.geometry.precision import float32_geometry

_PADDING_MODES = ("zeros", "border", "reflection")


class NonFiniteGridError(FloatingPointError):
    """A sampling grid holds NaN; the message names the function and the inputs that were not finite."""


def check_grid(grid: Tensor, where: str, inputs: dict[str, Tensor], raise_error: bool | None = None) -> Tensor | None:
    """Raise :class:`NonFiniteGridError` if ``grid`` holds a NaN (on the CPU), or flag it without a host sync.

    Infinite coordinates are let through: they come from finite points on the camera plane (z = 0), which
    ``grid_sample`` clamps like any point outside the image (forward and backward stay finite) and the
    losses mask as invalid; only NaN breaks ``grid_sample`` (module docstring).

    Raising needs the NaN test on the host, which on an accelerator is a blocking sync per warp. The backward
    crash the error prevents is the CPU kernel's, so elsewhere the test stays on the device: the result is a
    (B,) bool tensor, True for the samples whose grid holds a NaN, and ``warp_image`` makes those samples' warp
    NaN. The loss is then non-finite and the trainer skips the step before any backward (its skip decision is
    the step's one sync); the skipped-step message names the loss term instead of the warp input.

    Args:
        grid: (B, H, W, 2) sampling grid about to be given to ``grid_sample``.
        where: the caller, for the message.
        inputs: the tensors the grid was computed from, by name; the message lists the non-finite ones.
        raise_error: True raises (host sync), False returns the flag; None (default) raises on the CPU only.

    Returns:
        None when raising is on (and the grid has no NaN), else the per-sample NaN flag.
    """
    if raise_error is None:
        raise_error = grid.device.type == "cpu"
    if not raise_error:
        return torch.isnan(grid).flatten(1).any(dim=1)
    if not bool(torch.isnan(grid).any()):
        return None
    bad = [name for name, value in inputs.items() if not bool(torch.isfinite(value).all())]
    source = f"non-finite {', '.join(bad)}" if bad else "finite inputs (0 / 0 in the projection)"
    raise NonFiniteGridError(f"{where}: NaN in the sampling grid, from {source}")


def _intrinsic_block(matrix: Tensor, name: str, batch: int) -> Tensor:
    """The (B, 3, 3) block of a (B, 3, 3) or (B, 4, 4) intrinsics matrix, with a shape check."""
    if matrix.dim() != 3 or tuple(matrix.shape[1:]) not in ((3, 3), (4, 4)):
        raise ValueError(f"{name} must have shape (B, 3, 3) or (B, 4, 4), got {tuple(matrix.shape)}")
    if matrix.shape[0] != batch:
        raise ValueError(f"{name} has batch size {matrix.shape[0]}, expected {batch}")
    return matrix[:, :3, :3]


def pixel_grid(height: int, width: int, device: torch.device | None = None, dtype: torch.dtype | None = None) -> Tensor:
    """Homogeneous pixel coordinates of every pixel centre.

    Args:
        height: image height H.
        width: image width W.
        device: device of the result.
        dtype: floating dtype of the result (``torch.get_default_dtype()`` when None).

    Returns:
        (1, 3, H, W): channel 0 is the column ``u``, channel 1 the row ``v``, channel 2 ones.
    """
    if height < 1 or width < 1:
        raise ValueError(f"pixel_grid: height and width must be positive, got {height}x{width}")
    dtype = dtype if dtype is not None else torch.get_default_dtype()
    v, u = torch.meshgrid(
        torch.arange(height, device=device, dtype=dtype),
        torch.arange(width, device=device, dtype=dtype),
        indexing="ij",
    )
    return torch.stack([u, v, torch.ones_like(u)]).unsqueeze(0)


@float32_geometry
def backproject(depth: Tensor, inv_K: Tensor) -> Tensor:
    """Lift every pixel to the 3-D point at its depth, in the camera frame.

    Args:
        depth: (B, 1, H, W) depth along the optical axis (camera z).
        inv_K: (B, 3, 3) or (B, 4, 4) inverse intrinsics.

    Returns:
        (B, 3, H, W) points ``depth * K^-1 [u, v, 1]^T``.
    """
    if depth.dim() != 4 or depth.shape[1] != 1:
        raise ValueError(f"backproject: depth must have shape (B, 1, H, W), got {tuple(depth.shape)}")
    batch, _, height, width = depth.shape
    inv_k3 = _intrinsic_block(inv_K, "backproject: inv_K", batch)
    pixels = pixel_grid(height, width, device=depth.device, dtype=depth.dtype).reshape(1, 3, -1)
    rays = inv_k3.to(depth.dtype) @ pixels
    return rays.reshape(batch, 3, height, width) * depth


@float32_geometry
def transform_points(T: Tensor, points: Tensor) -> Tensor:
    """Apply a rigid transform to a batch of 3-D points.

    Args:
        T: (B, 4, 4) transform mapping points of frame ``a`` to frame ``b`` (``b_T_a``).
        points: (B, 3, *) points in frame ``a`` (any trailing spatial shape).

    Returns:
        (B, 3, *) the points in frame ``b``: ``R p + t``.
    """
    if T.dim() != 3 or tuple(T.shape[1:]) != (4, 4):
        raise ValueError(f"transform_points: T must have shape (B, 4, 4), got {tuple(T.shape)}")
    if points.dim() < 2 or points.shape[1] != 3:
        raise ValueError(f"transform_points: points must have shape (B, 3, ...), got {tuple(points.shape)}")
    if points.shape[0] != T.shape[0]:
        raise ValueError(f"transform_points: T has batch size {T.shape[0]}, points have {points.shape[0]}")
    flat = points.reshape(points.shape[0], 3, -1)
    moved = T[:, :3, :3] @ flat + T[:, :3, 3:]
    return moved.reshape(points.shape)


@float32_geometry
def project(points: Tensor, K: Tensor, eps: float = 1e-7) -> tuple[Tensor, Tensor]:
    """Project camera-frame points to pixel coordinates.

    Args:
        points: (B, 3, H, W) points in the camera frame.
        K: (B, 3, 3) or (B, 4, 4) intrinsics.
        eps: added to z before dividing, so that points on the image plane z = 0 give finite pixels.

    Returns:
        pixels: (B, 2, H, W) ``(u, v)`` of each point (meaningless where ``z <= 0``).
        z: (B, 1, H, W) depth of each point in this camera; ``z > 0`` means in front of it.
    """
    if points.dim() != 4 or points.shape[1] != 3:
        raise ValueError(f"project: points must have shape (B, 3, H, W), got {tuple(points.shape)}")
    k3 = _intrinsic_block(K, "project: K", points.shape[0])
    batch, _, height, width = points.shape
    image = (k3.to(points.dtype) @ points.reshape(batch, 3, -1)).reshape(batch, 3, height, width)
    z = image[:, 2:3]
    return image[:, :2] / (z + eps), z


@float32_geometry
def pixels_to_grid(pixels: Tensor, height: int, width: int, align_corners: bool) -> Tensor:
    """Normalise pixel coordinates to ``grid_sample``'s ``[-1, 1]`` range (see the module docstring).

    Args:
        pixels: (B, 2, H', W') ``(u, v)`` coordinates in the image that will be sampled.
        height: height H of the image that will be sampled.
        width: width W of the image that will be sampled.
        align_corners: the flag that will be passed to ``grid_sample``.

    Returns:
        (B, H', W', 2) sampling grid, last dimension ``(x_n, y_n)``.
    """
    if pixels.dim() != 4 or pixels.shape[1] != 2:
        raise ValueError(f"pixels_to_grid: pixels must have shape (B, 2, H, W), got {tuple(pixels.shape)}")
    if align_corners and (height < 2 or width < 2):
        raise ValueError(
            f"pixels_to_grid: align_corners=True needs an image of at least 2x2 pixels, got {height}x{width}"
        )
    u, v = pixels[:, 0], pixels[:, 1]
    if align_corners:
        x_n = 2.0 * u / (width - 1) - 1.0
        y_n = 2.0 * v / (height - 1) - 1.0
    else:
        x_n = (2.0 * u + 1.0) / width - 1.0
        y_n = (2.0 * v + 1.0) / height - 1.0
    return torch.stack([x_n, y_n], dim=-1)


@float32_geometry
def warp_image(
    source: Tensor,
    depth: Tensor,
    T_target_to_source: Tensor,
    K: Tensor,
    inv_K: Tensor,
    align_corners: bool = True,
    padding_mode: str = "border",
    check_nan: bool | None = None,
) -> tuple[Tensor, Tensor]:
    """Inverse-warp a source image into the target view using the target's depth and the relative pose.

    Both views share the intrinsics (one camera moving in time); the source may have a different size from
    the depth map only if ``K`` describes pixels of the source.

    Args:
        source: (B, C, H_s, W_s) image seen from the source camera.
        depth: (B, 1, H, W) depth of the target view.
        T_target_to_source: (B, 4, 4) transform mapping target-camera points into the source camera.
        K: (B, 3, 3) or (B, 4, 4) intrinsics.
        inv_K: (B, 3, 3) or (B, 4, 4) inverse intrinsics.
        align_corners: pixel-coordinate normalisation, used for ``pixels_to_grid`` and ``grid_sample`` alike.
        padding_mode: ``grid_sample`` padding for samples outside the source ("zeros", "border", "reflection").
        check_nan: ``check_grid``'s ``raise_error``: None raises on the CPU and, elsewhere, returns NaN warps for
            the samples whose grid holds a NaN (no host sync).

    Returns:
        warped: (B, C, H, W) the source sampled bilinearly where each target pixel lands.
        valid: (B, 1, H, W) 1 where the target pixel lands inside the source image area
        (``-0.5 <= u <= W_s - 0.5``, ``-0.5 <= v <= H_s - 0.5``) in front of the source camera (z > 0), else 0;
        source dtype.

    Raises:
        NonFiniteGridError: the grid holds a NaN and ``check_nan`` resolves to raising (module docstring); names the
        non-finite inputs.
    """
    if source.dim() != 4:
        raise ValueError(f"warp_image: source must have shape (B, C, H, W), got {tuple(source.shape)}")
    if padding_mode not in _PADDING_MODES:
        raise ValueError(f"warp_image: padding_mode must be one of {_PADDING_MODES}, got '{padding_mode}'")
    if depth.dim() == 4 and depth.shape[0] != source.shape[0]:
        raise ValueError(f"warp_image: depth has batch size {depth.shape[0]}, source has {source.shape[0]}")
    height, width = source.shape[2], source.shape[3]
    points = transform_points(T_target_to_source, backproject(depth, inv_K))
    pixels, z = project(points, K)
    grid = pixels_to_grid(pixels, height, width, align_corners)
    inputs = {"depth": depth, "T_target_to_source": T_target_to_source, "K": K, "inv_K": inv_K}
    nan_grid = check_grid(grid, "warp_image", inputs, raise_error=check_nan)
    warped = F.grid_sample(
        source, grid.to(source.dtype), mode="bilinear", padding_mode=padding_mode, align_corners=align_corners
    )
    if nan_grid is not None:
        warped = torch.where(nan_grid.view(-1, 1, 1, 1), torch.full_like(warped, float("nan")), warped)
    # Inside means within the image area [-0.5, W - 0.5], not within grid [-1, 1]: with align_corners=True the
    # latter puts border pixels of an identity warp outside through round-off, and it would depend on the flag.
    u, v = pixels[:, :1], pixels[:, 1:]
    inside = (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5) & (v <= height - 0.5)
    valid = (inside & (z > 0)).to(source.dtype)
    return warped, valid
