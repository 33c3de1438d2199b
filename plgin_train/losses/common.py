"""Helpers shared by the loss modules: schema look-ups, argument checks, precision, SSIM, sparse grids, warps.

* ``fetch``: a batch or outputs entry, or a KeyError naming the loss and the missing key.
* ``fetch_intrinsics``: ``("K", s)`` and ``("inv_K", s)``, the model's learned ones when it predicts them, else
  the batch's calibration. Every loss that projects or back-projects takes its intrinsics from here.
* ``source_frames``, ``check_frame_ids``, ``check_scales``, ``check_grid``: constructor argument checks with
  messages that name the loss.
* ``full_precision``: the float32 promotion of the geometric losses.
* ``ssim_valid`` (with ``SSIM_C1``, ``SSIM_C2``, on the 3x3 window mean ``box_mean3``): the 3x3 SSIM
  dissimilarity of monodepth2 (on padded images), vid2depth and Gordon et al.
* ``draw_grid_offsets``, ``sample_grid``: the sparse pixel grid of WCL and ICP.
* ``reconstruct_pairs``: one frame's image warped into another's view at each scale (Zhou et al., vid2depth,
  Gordon et al.).
"""

from __future__ import annotations

from collections.abc import Hashable, Iterator, Mapping, Sequence
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

from plgin_train.geometry.camera import warp_image

#: SSIM stabilisers for images in [0, 1]: (k1 L)^2 and (k2 L)^2 with k1 = 0.01, k2 = 0.03, L = 1.
SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


def fetch(container: Mapping[Hashable, Any], key: Hashable, container_name: str, owner: str) -> Any:
    """``container[key]``, or a KeyError naming the loss, the container and the missing key.

    Args:
        container: the batch or the model outputs.
        key: schema key, e.g. ``("depth_full", 0, 1)``.
        container_name: "batch" or "outputs", for the message.
        owner: the loss asking, for the message.
    """
    if key not in container:
        present = ", ".join(sorted(repr(k) for k in container))
        raise KeyError(f"{owner}: {container_name} has no key {key!r} (present: {present})")
    return container[key]


def fetch_intrinsics(
    batch: Mapping[Hashable, Any], outputs: Mapping[Hashable, Any], scale: int, owner: str
) -> tuple[Tensor, Tensor]:
    """``(K, inv_K)`` of scale ``s``: the outputs' ``("K", s)`` / ``("inv_K", s)`` when present, else the batch's.

    A pose network that learns the intrinsics (``resnet_pose`` with ``learn_intrinsics``, Gordon et al.) writes
    them into the outputs (``plgin_train.schema``); the losses then warp with the predicted camera, so that the
    intrinsics get the photometric gradient. Otherwise the dataset's calibration is used.

    Args:
        batch: the batch.
        outputs: the model outputs.
        scale: pyramid scale ``s``.
        owner: the loss asking, for the message of a missing key.

    Returns:
        ``K`` and ``inv_K``, each (B, 4, 4) (or (B, 3, 3) as given).
    """
    source, name = (outputs, "outputs") if ("K", scale) in outputs else (batch, "batch")
    return fetch(source, ("K", scale), name, owner), fetch(source, ("inv_K", scale), name, owner)


def source_frames(frame_ids: Sequence[int], owner: str) -> list[int]:
    """The source frame ids (every id but 0), or a ValueError if there is none.

    Unlike ``check_frame_ids`` the target frame 0 need not be listed (the photometric losses read it from the
    batch whatever ``frame_ids`` says).
    """
    sources = [f for f in frame_ids if f != 0]
    if not sources:
        raise ValueError(f"{owner}: frame_ids {list(frame_ids)} has no source frame (f != 0)")
    return sources


def check_frame_ids(frame_ids: Sequence[int], owner: str) -> tuple[int, ...]:
    """The source frame ids (every id but 0), or a ValueError if 0 or all sources are missing."""
    frame_ids = tuple(frame_ids)
    if 0 not in frame_ids:
        raise ValueError(f"{owner}: frame_ids must contain the target frame 0, got {list(frame_ids)}")
    sources = tuple(f for f in frame_ids if f != 0)
    if not sources:
        raise ValueError(f"{owner}: frame_ids needs at least one source frame besides 0, got {list(frame_ids)}")
    return sources


def check_scales(scales: Sequence[int], owner: str) -> list[int]:
    """``scales`` as a list, or a ValueError if it is empty."""
    if not scales:
        raise ValueError(f"{owner}: scales must not be empty")
    return list(scales)


def check_grid(n_c: int, n_r: int, owner: str) -> None:
    """A ValueError unless both grid intervals are positive."""
    if n_c < 1 or n_r < 1:
        raise ValueError(f"{owner}: grid intervals n_c and n_r must be >= 1, got n_c={n_c}, n_r={n_r}")


def full_precision(tensor: Tensor) -> Tensor:
    """``tensor`` in float32 if it is a half-precision float, else unchanged.

    The geometric losses run their maths in float32 or better (with autocast disabled): in bfloat16 an 80 m
    coordinate is rounded to ~0.3 m, far more than the sqrt(eps) = 3 cm resolution of the Sinkhorn kernel.
    """
    return tensor.float() if tensor.dtype in (torch.float16, torch.bfloat16) else tensor


def _window_sum3(x: Tensor) -> Tensor:
    """Sum of every 3x3 window of the last two dimensions, without padding, as two separable 3-term sums."""
    rows = x[..., :-2] + x[..., 1:-1] + x[..., 2:]
    return rows[..., :-2, :] + rows[..., 1:-1, :] + rows[..., 2:, :]


class _BoxMean3(torch.autograd.Function):
    """The valid 3x3 window mean with its adjoint as backward: each input pixel receives 1/9 of the gradient of
    every window that contains it, i.e. the window sum of the gradient zero-padded by two pixels. One pass of
    sums instead of autograd's six slice backwards (each a zero-filled full-size tensor)."""

    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:  # type: ignore[override]
        return _window_sum3(x) / 9

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:  # type: ignore[override]
        return _window_sum3(F.pad(grad, (2, 2, 2, 2))) / 9


def box_mean3(x: Tensor) -> Tensor:
    """Mean of every 3x3 window of the last two dimensions, without padding (``avg_pool2d(x, 3, 1)``).

    Computed as two separable running sums of three shifted slices, with the adjoint as backward: faster than
    ``avg_pool2d`` on the CPU, forward and backward, and equal to it up to float rounding (the summation order
    differs).

    Args:
        x: (..., H, W) with H and W at least 3; any leading dimensions.

    Returns:
        (..., H - 2, W - 2): entry ``(i, j)`` is the mean of the window centred on pixel ``(i + 1, j + 1)``.
    """
    return _BoxMean3.apply(x)


def ssim_valid(x: Tensor, y: Tensor) -> Tensor:
    """Per-window SSIM dissimilarity on 3x3 windows without padding.

    The leading dimensions broadcast: comparing S images with one target, ``x`` (S, B, C, H, W) against ``y``
    (1, B, C, H, W), computes the target's window statistics once instead of S times.

    Args:
        x: (..., C, H, W) image in [0, 1], H and W at least 3.
        y: (..., C, H, W) image in [0, 1], broadcastable with ``x``.

    Returns:
        (..., C, H - 2, W - 2) ``clamp((1 - SSIM) / 2, 0, 1)``, the broadcast shape; entry ``(i, j)`` is the
        window centred on pixel ``(i + 1, j + 1)``. 0 for identical images.
    """
    if x.dim() < 3 or x.dim() != y.dim() or x.shape[-3:] != y.shape[-3:]:
        raise ValueError(
            f"ssim_valid: x and y must be (..., C, H, W) images of one size, got {tuple(x.shape)}, {tuple(y.shape)}"
        )
    try:
        torch.broadcast_shapes(x.shape, y.shape)
    except RuntimeError:
        raise ValueError(f"ssim_valid: the shapes {tuple(x.shape)} and {tuple(y.shape)} do not broadcast") from None
    if x.shape[-2] < 3 or x.shape[-1] < 3:
        raise ValueError(f"ssim_valid: images must be at least 3x3, got {tuple(x.shape[-2:])}")
    mu_x = box_mean3(x)
    mu_y = box_mean3(y)
    sigma_x = box_mean3(x * x) - mu_x * mu_x
    sigma_y = box_mean3(y * y) - mu_y * mu_y
    sigma_xy = box_mean3(x * y) - mu_x * mu_y
    numerator = (2 * mu_x * mu_y + SSIM_C1) * (2 * sigma_xy + SSIM_C2)
    denominator = (mu_x * mu_x + mu_y * mu_y + SSIM_C1) * (sigma_x + sigma_y + SSIM_C2)
    return torch.clamp((1 - numerator / denominator) / 2, 0, 1)


def draw_grid_offsets(n_c: int, n_r: int, height: int, width: int) -> tuple[int, int]:
    """Random grid offsets from torch's global (CPU) generator, so a seeded trainer reproduces them.

    Args:
        n_c: vertical interval (rows).
        n_r: horizontal interval (columns).
        height: image height; offsets are also kept below it so that a coarse scale keeps at least one row.
        width: image width, likewise for columns.

    Returns:
        ``(m_c, m_r)`` with ``0 <= m_c < min(n_c, height)`` and ``0 <= m_r < min(n_r, width)``.
    """
    m_c = int(torch.randint(min(n_c, height), (1,)))
    m_r = int(torch.randint(min(n_r, width), (1,)))
    return m_c, m_r


def sample_grid(image: Tensor, n_c: int, n_r: int, m_c: int, m_r: int) -> Tensor:
    """Values on the sparse pixel grid: rows ``m_c, m_c + n_c, ...`` and columns ``m_r, m_r + n_r, ...``.

    Args:
        image: (B, C, H, W) per-pixel values (here back-projected points, C = 3).
        n_c: vertical interval.
        n_r: horizontal interval.
        m_c: row offset, ``0 <= m_c < min(n_c, H)``.
        m_r: column offset, ``0 <= m_r < min(n_r, W)``.

    Returns:
        (B, C, N) the sampled values in row-major order, ``N = ceil((H - m_c) / n_c) * ceil((W - m_r) / n_r)``.
    """
    if image.dim() != 4:
        raise ValueError(f"sample_grid: image must have shape (B, C, H, W), got {tuple(image.shape)}")
    height, width = image.shape[-2:]
    if not (0 <= m_c < min(n_c, height) and 0 <= m_r < min(n_r, width)):
        raise ValueError(
            f"sample_grid: offsets (m_c, m_r) = ({m_c}, {m_r}) must satisfy 0 <= m_c < min(n_c, H) = "
            f"{min(n_c, height)} and 0 <= m_r < min(n_r, W) = {min(n_r, width)}"
        )
    return image[:, :, m_c::n_c, m_r::n_r].flatten(2)


class Reconstruction(NamedTuple):
    """Frame ``other_id``'s image warped into frame ``target_id``'s view at one scale, and what warped it.

    Shapes at scale ``s`` of an H x W input: images (B, 3, H/2^s, W/2^s), maps (B, 1, H/2^s, W/2^s).
    """

    #: Pyramid scale ``s``.
    scale: int
    #: The frame whose view is reconstructed.
    target_id: int
    #: The frame whose image is warped.
    other_id: int
    #: ``("color", target_id, s)``.
    target: Tensor
    #: ``("color", other_id, s)`` sampled at the target pixels' projections (bilinear, border padding).
    warped: Tensor
    #: The warp's validity mask: the target pixel lands inside the other image, in front of its camera.
    valid: Tensor
    #: ``("depth", target_id, s)``, the depth that was back-projected.
    depth: Tensor
    #: ``("T", target_id, other_id)``, mapping target-camera points into the other camera.
    pose: Tensor
    #: ``("K", s)`` (``fetch_intrinsics``: the learned intrinsics when the model predicts them).
    K: Tensor
    #: ``("inv_K", s)``, likewise.
    inv_K: Tensor


def reconstruct_pairs(
    batch: dict,
    outputs: dict,
    pairs: Sequence[tuple[int, int]],
    scales: Sequence[int],
    align_corners: bool,
    owner: str,
) -> Iterator[Reconstruction]:
    """Each ``(target_id, other_id)`` pair reconstructed at each scale, scales outermost.

    The target depth ``("depth", target_id, s)`` at its own resolution and ``("K", s)`` (``fetch_intrinsics``)
    warp ``("color", other_id, s)`` into the target with ``("T", target_id, other_id)``, bilinearly with border
    padding. Keys are fetched lazily, in the order target image, depth, intrinsics, other image, pose, so a
    missing key is reported when the loop reaches it.

    Args:
        batch: the batch (schema.py).
        outputs: the model outputs.
        pairs: ``(target_id, other_id)`` frame pairs, e.g. ``[(0, f) for f in sources]``.
        scales: pyramid scales.
        align_corners: pixel normalisation of the warp (see ``plgin_train.geometry.camera``).
        owner: the loss asking, for the messages of missing keys.

    Yields:
        One ``Reconstruction`` per scale and pair.
    """
    for scale in scales:
        for target_id, other_id in pairs:
            target = fetch(batch, ("color", target_id, scale), "batch", owner)
            depth = fetch(outputs, ("depth", target_id, scale), "outputs", owner)
            K, inv_K = fetch_intrinsics(batch, outputs, scale, owner)
            other = fetch(batch, ("color", other_id, scale), "batch", owner)
            pose = fetch(outputs, ("T", target_id, other_id), "outputs", owner)
            warped, valid = warp_image(other, depth, pose, K, inv_K, align_corners, "border")
            yield Reconstruction(scale, target_id, other_id, target, warped, valid, depth, pose, K, inv_K)
