"""Gordon et al. 2019's depth consistency loss ("Depth from videos in the wild"), single scale.

For an ordered pair (i, j): frame j's depth is back-projected, moved into camera i by ``("T", j, i)`` and
projected with ``("K", 0)`` (``fetch_intrinsics``: the learned intrinsics when the model predicts them), giving
pixel positions in i and the transformed depth ``z'``. Frame i's depth
is bilinearly sampled there (``D_i_res``); ``valid`` = inside image i and ``z' > 0``;
``closer = valid & (z' < D_i_res)`` keeps the points of j that land in front of i's surface (points that would
occlude what i sees, so i should have seen them); the error is ``mean(|D_i_res - z'| * closer)`` over all pixels
of the batch. Both directions of each pair (0, f) are summed over the sources. This follows ``depth_error`` of
``rgbd_consistency_loss`` in ``depth_from_video_in_the_wild/consistency_losses.py``; ``warp_depth`` is the
shared first half, which ``gordon.py`` reuses for its occlusion mask and depth-proximity weight.

"Inside" means within the pixel-centre range ``[0, W - 1] x [0, H - 1]`` (pixel centres at integers,
``plgin_train.geometry.camera``), where bilinear sampling interpolates between four real pixels, widened by
``INSIDE_TOLERANCE`` pixels so that a point landing on an edge pixel up to rounding still counts. The outer
half pixel is excluded: there the sample is an extrapolation (the border value) and would penalise depth maps
that agree. ``align_corners`` only selects the normalisation of the sampling grid; both choices sample pixel
``u`` exactly at ``u``. The masks carry no gradient; the error's gradient reaches both depth maps (through
``z'`` and ``D_i_res``) and the pose.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from plgin_train.geometry.camera import backproject, pixels_to_grid, project, transform_points
from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import check_frame_ids, fetch, fetch_intrinsics, full_precision
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS

#: Pixels by which a projected point may leave the pixel-centre range and still count as inside.
INSIDE_TOLERANCE = 1e-3


def warp_depth(
    depth_i: Tensor, depth_j: Tensor, T_j_to_i: Tensor, K: Tensor, inv_K: Tensor, align_corners: bool = True
) -> tuple[Tensor, Tensor, Tensor]:
    """Frame j's depth moved into camera i, and frame i's depth sampled where it lands.

    Args:
        depth_i: (B, 1, H, W) depth of frame i.
        depth_j: (B, 1, H, W) depth of frame j.
        T_j_to_i: (B, 4, 4) transform mapping camera-j points into camera i (``("T", j, i)``).
        K: (B, 3, 3) or (B, 4, 4) intrinsics shared by both frames.
        inv_K: its inverse.
        align_corners: pixel normalisation for ``pixels_to_grid`` and ``grid_sample``.

    Returns:
        resampled: (B, 1, H, W) ``D_i_res``, frame i's depth at the projections of frame j's pixels.
        z: (B, 1, H, W) ``z'``, the depth of frame j's points in camera i.
        valid: (B, 1, H, W) bool, the projection is inside image i and in front of camera i.
    """
    if depth_i.dim() != 4 or depth_i.shape[1] != 1 or depth_i.shape != depth_j.shape:
        raise ValueError(
            "depth_consistency: depth_i and depth_j must be (B, 1, H, W) of one shape, got "
            f"{tuple(depth_i.shape)} and {tuple(depth_j.shape)}"
        )
    height, width = depth_i.shape[-2:]
    pixels, z = project(transform_points(T_j_to_i, backproject(depth_j, inv_K)), K)
    u, v = pixels[:, 0:1], pixels[:, 1:2]
    tol = INSIDE_TOLERANCE
    inside = (u >= -tol) & (u <= width - 1 + tol) & (v >= -tol) & (v <= height - 1 + tol)
    in_front = z > 0
    grid = pixels_to_grid(pixels, height, width, align_corners)
    # Points outside or behind camera i (whose pixels are meaningless) sample the image centre instead, so
    # that sampling and its backward stay finite; they are masked out anyway.
    grid = torch.where((inside & in_front).squeeze(1).unsqueeze(-1), grid, torch.zeros_like(grid))
    resampled = F.grid_sample(depth_i, grid, mode="bilinear", padding_mode="border", align_corners=align_corners)
    return resampled, z, inside & in_front


def depth_consistency_error(
    depth_i: Tensor, depth_j: Tensor, T_j_to_i: Tensor, K: Tensor, inv_K: Tensor, align_corners: bool = True
) -> tuple[Tensor, Tensor]:
    """Per-pixel depth consistency error of frame j's depth warped into frame i (arguments: ``warp_depth``).

    Returns:
        error: (B, 1, H, W) ``|D_i_res - z'|`` where ``closer``, else 0, at frame j's pixels.
        closer: (B, 1, H, W) bool mask ``valid & (z' < D_i_res)``.
    """
    resampled, z, valid = warp_depth(depth_i, depth_j, T_j_to_i, K, inv_K, align_corners)
    closer = valid & (z < resampled)
    error = torch.where(closer, (resampled - z).abs(), torch.zeros_like(z))
    return error, closer


@LOSSES.register("depth_consistency")
class DepthConsistencyLoss(Loss):
    """``weight * sum_f [mean E(0 <- f) + mean E(f <- 0)]`` at scale 0 (Gordon et al.: weight 1e-2).

    Args:
        weight: loss weight.
        align_corners: normalisation convention of the sampling grid (see the module docstring).
        frame_ids: frame ids of the batch; 0 is the target, every other id a source.
    """

    needs = frozenset({DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS})

    def __init__(
        self, *, weight: float = 1e-2, align_corners: bool = True, frame_ids: Sequence[int] = (0, -1, 1)
    ) -> None:
        super().__init__()
        self.sources = check_frame_ids(frame_ids, "depth_consistency")
        self.weight = weight
        self.align_corners = align_corners

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"depth_consistency": weighted loss}``; reads ``("depth", f, 0)``, ``("T", 0, f)``,
        ``("T", f, 0)``, ``("K", 0)`` and ``("inv_K", 0)`` (``fetch_intrinsics``)."""
        name = "depth_consistency"
        K, inv_K = (full_precision(m) for m in fetch_intrinsics(batch, outputs, 0, name))
        depth_0 = full_precision(fetch(outputs, ("depth", 0, 0), "outputs", name))
        total = None
        with torch.autocast(device_type=K.device.type, enabled=False):
            for f in self.sources:
                depth_f = full_precision(fetch(outputs, ("depth", f, 0), "outputs", name))
                for depth_i, depth_j, key in ((depth_0, depth_f, ("T", f, 0)), (depth_f, depth_0, ("T", 0, f))):
                    T_j_to_i = full_precision(fetch(outputs, key, "outputs", name))
                    error, _ = depth_consistency_error(depth_i, depth_j, T_j_to_i, K, inv_K, self.align_corners)
                    total = error.mean() if total is None else total + error.mean()
        return {name: self.weight * total}
