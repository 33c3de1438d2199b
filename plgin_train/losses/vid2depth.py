"""vid2depth's reconstruction loss (Mahjourian et al. 2018): masked L1 and valid-window SSIM at 4 scales.

What is implemented (as research/vid2depth `model.py`; FIDELITY.md lists the differences):

* At every scale ``s`` the target depth ``("depth", j, s)`` at its own resolution and ``("K", s)`` warp the
  source ``("color", i, s)`` into the target ``j`` with ``("T", j, i)`` (bilinear, border padding), exactly
  like Zhou et al.'s view synthesis. With ``all_pairs`` (the vid2depth configs) the pairs ``(j, i)`` are
  vid2depth's: both directions of every pair of neighbouring frames (``icp.adjacent_pairs``; 4 pairs for
  frames (-1, 0, 1)), each frame's depth reconstructing its neighbours' views; without it the target is frame
  0 and the pairs are ``(0, f)``, as in the other baselines of this package.
* ``mask``: the warp's validity mask (the target pixel lands inside the source image, in front of its
  camera). vid2depth masks pixels that project outside the source instead of letting border padding invent
  values for them.
* L1 term: ``mean_c |warped - target|`` per pixel times the mask.
* SSIM term: ``clip((1 - SSIM) / 2, 0, 1)`` with 3x3 means and (co)variances over **valid** windows (no
  padding, so the map is ``(H - 2) x (W - 2)``, centred on the interior pixels), averaged over channels, times
  a 3x3 pooling of the mask: ``ssim_mask = "average"`` (vid2depth: ``avg_pool2d`` of the mask, so a window
  counts by its fraction of valid pixels) or ``"erode"`` (a window counts only when all nine of its pixels
  are valid, the min-pool that a comment in vid2depth's code proposes instead; Gordon et al.'s loss uses it).
* Reduction of each map: its mean over all of its pixels (masked pixels count as zero), as vid2depth does;
  ``normalize_by_valid=True`` divides by the number of valid pixels instead (which removes the incentive to
  push pixels out of the source view that a plain mean has).
* ``total = weight * sum_s sum_pairs (l1_weight * L1 + ssim_weight * SSIM)``: summed over pairs and scales
  with no per-scale factor, as vid2depth sums its per-scale reconstruction losses.

``masked_l1_ssim`` (on ``ssim_valid`` of ``common.py``) is reused by Gordon et al.'s photometric loss (``gordon.py``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import check_scales, reconstruct_pairs, source_frames, ssim_valid
from plgin_train.losses.icp import adjacent_pairs
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS


def _reduce(error: Tensor, mask: Tensor, normalize_by_valid: bool) -> Tensor:
    """Mean of ``error * mask`` over all entries, or its sum over the number of valid entries."""
    masked = error * mask
    if normalize_by_valid:
        return masked.sum() / mask.sum().clamp_min(1.0)
    return masked.mean()


SSIM_MASKS = ("average", "erode")


def masked_l1_ssim(
    warped: Tensor, target: Tensor, mask: Tensor, normalize_by_valid: bool = False, ssim_mask: str = "erode"
) -> tuple[Tensor, Tensor]:
    """Masked L1 and valid-window SSIM errors of a reconstruction (see the module docstring).

    Args:
        warped: (B, C, H, W) source warped into the target view.
        target: (B, C, H, W) target image.
        mask: (B, 1, H, W) 1 where the reconstruction is valid, else 0 (no gradient is taken through it).
        normalize_by_valid: divide by the number of valid pixels (windows) instead of all of them.
        ssim_mask: 3x3 pooling of the mask for the SSIM windows, ``"average"`` or ``"erode"``.

    Returns:
        l1: scalar, reduced ``mean_c |warped - target| * mask``.
        ssim: scalar, reduced ``mean_c ssim_valid(warped, target) * pool_3x3(mask)``.
    """
    if mask.dim() != 4 or mask.shape[1] != 1 or mask.shape[0] != target.shape[0] or mask.shape[2:] != target.shape[2:]:
        raise ValueError(
            f"masked_l1_ssim: mask must be (B, 1, H, W) matching {tuple(target.shape)}, got {tuple(mask.shape)}"
        )
    if ssim_mask not in SSIM_MASKS:
        raise ValueError(f"masked_l1_ssim: ssim_mask must be one of {SSIM_MASKS}, got '{ssim_mask}'")
    mask = mask.detach().to(target.dtype)
    l1 = _reduce((warped - target).abs().mean(1, keepdim=True), mask, normalize_by_valid)
    pooled = F.avg_pool2d(mask, 3, 1) if ssim_mask == "average" else -F.max_pool2d(-mask, 3, 1)
    ssim = _reduce(ssim_valid(warped, target).mean(1, keepdim=True), pooled, normalize_by_valid)
    return l1, ssim


def check_l1_ssim_weights(l1_weight: float, ssim_weight: float, owner: str) -> None:
    """A ValueError unless the weights of ``masked_l1_ssim``'s two terms are both non-negative."""
    if l1_weight < 0 or ssim_weight < 0:
        raise ValueError(f"{owner}: l1_weight and ssim_weight must be >= 0, got {l1_weight}, {ssim_weight}")


@LOSSES.register("vid2depth_photometric")
class Vid2DepthPhotometric(Loss):
    """vid2depth's multi-scale masked L1 + SSIM reconstruction loss (see the module docstring).

    Args:
        weight: multiplier of both terms.
        l1_weight: weight of the L1 term (vid2depth: 0.85).
        ssim_weight: weight of the SSIM term (vid2depth: 0.15).
        normalize_by_valid: divide each masked map by its number of valid pixels instead of all pixels.
        ssim_mask: 3x3 pooling of the validity mask for the SSIM windows (vid2depth: ``"average"``).
        all_pairs: reconstruct every ordered pair of neighbouring frames (vid2depth); needs every frame's
            depth and both pose directions, and ``("T", j, i)`` for pairs without frame 0 (5-frame samples).
        align_corners: pixel normalisation of the warp (see ``plgin_train.geometry.camera``); True is exact.
        frame_ids: frame offsets of the sample; every non-zero one is a source.
        scales: scales used, each with ``("color", f, s)``, ``("K", s)`` and ``("depth", j, s)``.
    """

    def __init__(
        self,
        *,
        weight: float = 1.0,
        l1_weight: float = 0.85,
        ssim_weight: float = 0.15,
        normalize_by_valid: bool = False,
        ssim_mask: str = "average",
        all_pairs: bool = False,
        align_corners: bool = True,
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        self.source_ids = source_frames(frame_ids, "vid2depth_photometric")
        self.scales = check_scales(scales, "vid2depth_photometric")
        check_l1_ssim_weights(l1_weight, ssim_weight, "vid2depth_photometric")
        self.weight = weight
        self.l1_weight = l1_weight
        self.ssim_weight = ssim_weight
        if ssim_mask not in SSIM_MASKS:
            raise ValueError(f"vid2depth_photometric: ssim_mask must be one of {SSIM_MASKS}, got '{ssim_mask}'")
        self.normalize_by_valid = normalize_by_valid
        self.ssim_mask = ssim_mask
        self.align_corners = align_corners
        self.pairs = adjacent_pairs([0, *self.source_ids]) if all_pairs else [(0, f) for f in self.source_ids]
        # The requirement depends on a constructor argument, so the instance attribute shadows the class one.
        self.needs = frozenset({DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS}) if all_pairs else frozenset()

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Compute the loss.

        Returns:
            ``l1`` and ``ssim``: weighted scalars (``weight * l1_weight * sum L1``, ``weight * ssim_weight *
            sum SSIM``); ``_warped``: (B, 3, H, W) the first pair's warped source at the finest scale (detached).
        """
        owner = "vid2depth_photometric"
        finest = min(self.scales)
        l1_terms, ssim_terms = [], []
        for view in reconstruct_pairs(batch, outputs, self.pairs, self.scales, self.align_corners, owner):
            l1, ssim = masked_l1_ssim(view.warped, view.target, view.valid, self.normalize_by_valid, self.ssim_mask)
            l1_terms.append(l1)
            ssim_terms.append(ssim)
            if view.scale == finest and (view.target_id, view.other_id) == self.pairs[0]:
                logged_warp = view.warped.detach()
        return {
            "l1": self.weight * self.l1_weight * torch.stack(l1_terms).sum(),
            "ssim": self.weight * self.ssim_weight * torch.stack(ssim_terms).sum(),
            "_warped": logged_warp,
        }
