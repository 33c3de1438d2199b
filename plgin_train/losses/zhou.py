"""Zhou et al. (SfMLearner) view synthesis: multi-scale L1 with explainability masks, and their regulariser."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import check_scales, fetch, reconstruct_pairs, source_frames
from plgin_train.schema import EXPLAINABILITY_MASK

#: Lower clamp of the mask inside the log, so a saturated sigmoid gives a large finite penalty (-log 1e-7 ~ 16).
MASK_LOG_EPS = 1e-7


def _check_mask(mask: Tensor, reference: Tensor, key: tuple, name: str) -> None:
    expected = (reference.shape[0], 1, *reference.shape[2:])
    if tuple(mask.shape) != expected:
        raise ValueError(f"{name}: outputs[{key!r}] has shape {tuple(mask.shape)}, expected {expected}")


@LOSSES.register("view_synthesis_l1")
class ViewSynthesisL1(Loss):
    """Zhou et al.'s view-synthesis loss.

    At every scale ``s`` the target-view depth ``("depth", 0, s)`` at its own resolution and the intrinsics
    ``("K", s)`` (already divided by ``2^s``) warp each source ``("color", f, s)`` of the area-downsampled
    pyramid into the target with ``("T", 0, f)``, bilinearly. The error is
    ``pixel_scale * mean_c |warped - ("color", 0, s)|`` per pixel, times the warp's validity mask (0 where the
    target pixel projects outside the source image or behind its camera), times the explainability mask
    ``("exp_mask", f, s)`` when ``use_explainability``; it is averaged over all pixels (masked ones count as
    0) and **summed** over sources and scales (no per-scale weight), times ``weight``.

    Reference scale: both references compute the L1 on images mapped to [-1, 1] (``2 x - 1``: the TF
    original's ``preprocess_image``, the PyTorch port's ``Normalize(0.5, 0.5)``), i.e. on twice the [0, 1]
    difference; ``pixel_scale = 2`` reproduces that, so the paper's smoothness 0.5, explainability 0.2 and
    lambda_w = 7 keep their balance against this term. ``pixel_scale = 1`` is the L1 on [0, 1] images.

    Out-of-view samples follow the PyTorch port (``inverse_warp``'s ``valid_points`` multiply the difference):
    they are excluded, not border-padded into a made-up error. The TF original instead samples them as 0 on its
    [-1, 1] images (mid grey) and keeps the resulting error, which carries no gradient to depth or pose but
    still counts in the mean. Remaining difference from the port: the validity test accepts the half-pixel
    band outside the border pixel centres (``-0.5 <= u <= W - 0.5``, sampled with border padding there), the
    port stops at the centres (``0 <= u <= W - 1``), and points behind the source camera are invalid here,
    where the port clamps their depth to 1e-3.

    Args:
        weight: multiplier of the total.
        use_explainability: multiply the error by the pose network's explainability masks.
        pixel_scale: factor of the per-pixel L1; 2 (the references' [-1, 1] images) or 1 ([0, 1]).
        align_corners: pixel normalisation of the warp (see ``plgin_train.geometry.camera``); True is exact.
        frame_ids: frame offsets of the sample; every non-zero one is a source.
        scales: scales used.
    """

    def __init__(
        self,
        *,
        weight: float = 1.0,
        use_explainability: bool = True,
        pixel_scale: float = 2.0,
        align_corners: bool = True,
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        self.source_ids = source_frames(frame_ids, "view_synthesis_l1")
        self.scales = check_scales(scales, "view_synthesis_l1")
        if not pixel_scale > 0:
            raise ValueError(f"view_synthesis_l1: pixel_scale must be positive, got {pixel_scale}")
        self.weight = weight
        self.use_explainability = use_explainability
        self.pixel_scale = pixel_scale
        self.align_corners = align_corners
        # The requirement depends on a constructor argument, so the instance attribute shadows the class one.
        self.needs = frozenset({EXPLAINABILITY_MASK}) if use_explainability else frozenset()

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Compute the loss.

        Returns:
            ``view_synthesis``: weighted scalar; ``_warped``: (B, 3, H, W) first source warped at the finest
            scale (detached).
        """
        owner = "view_synthesis_l1"
        finest = min(self.scales)
        terms = []
        pairs = [(0, f) for f in self.source_ids]
        for view in reconstruct_pairs(batch, outputs, pairs, self.scales, self.align_corners, owner):
            error = self.pixel_scale * (view.warped - view.target).abs().mean(1, keepdim=True) * view.valid
            if self.use_explainability:
                key = ("exp_mask", view.other_id, view.scale)
                mask = fetch(outputs, key, "outputs", owner)
                _check_mask(mask, view.target, key, owner)
                error = error * mask
            terms.append(error.mean())
            if view.scale == finest and view.other_id == self.source_ids[0]:
                logged_warp = view.warped.detach()
        return {"view_synthesis": torch.stack(terms).sum() * self.weight, "_warped": logged_warp}


@LOSSES.register("explainability")
class ExplainabilityRegularizer(Loss):
    """Zhou et al.'s explainability regulariser: cross-entropy of every mask against the all-ones label.

    ``weight * sum_{s, f} mean(-log(clamp(("exp_mask", f, s), 1e-7)))``, which keeps the masks from
    collapsing to 0 (the trivial minimiser of the masked view-synthesis loss).

    Args:
        weight: multiplier of the total (0.2 in the paper).
        frame_ids: frame offsets of the sample; every non-zero one has a mask.
        scales: scales used.
    """

    needs = frozenset({EXPLAINABILITY_MASK})

    def __init__(
        self,
        *,
        weight: float = 0.2,
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        self.source_ids = source_frames(frame_ids, "explainability")
        self.scales = check_scales(scales, "explainability")
        self.weight = weight

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"explainability": weighted scalar}``."""
        terms = []
        for scale in self.scales:
            for f in self.source_ids:
                mask = fetch(outputs, ("exp_mask", f, scale), "outputs", "explainability")
                terms.append(-torch.log(mask.clamp_min(MASK_LOG_EPS)).mean())
        return {"explainability": torch.stack(terms).sum() * self.weight}
