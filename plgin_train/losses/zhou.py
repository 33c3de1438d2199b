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
    pyramid into the target with ``("T", 0, f)``, bilinearly with border padding (the original clamps sample
    coordinates to the image). The error is ``mean_c |warped - ("color", 0, s)|`` per pixel, multiplied by the
    explainability mask ``("exp_mask", f, s)`` when ``use_explainability``, averaged over pixels and **summed**
    over sources and scales (no per-scale weight), times ``weight``.

    Args:
        weight: multiplier of the total.
        use_explainability: multiply the error by the pose network's explainability masks.
        align_corners: pixel normalisation of the warp (see ``plgin_train.geometry.camera``); True is exact.
        frame_ids: frame offsets of the sample; every non-zero one is a source.
        scales: scales used.
    """

    def __init__(
        self,
        *,
        weight: float = 1.0,
        use_explainability: bool = True,
        align_corners: bool = True,
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        self.source_ids = source_frames(frame_ids, "view_synthesis_l1")
        self.scales = check_scales(scales, "view_synthesis_l1")
        self.weight = weight
        self.use_explainability = use_explainability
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
            error = (view.warped - view.target).abs().mean(1, keepdim=True)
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
