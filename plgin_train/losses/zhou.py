"""Zhou et al. (SfMLearner) view synthesis: multi-scale L1 with explainability masks, and their regulariser."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import check_scales, fetch, reconstruct_pairs, source_frames
from plgin_train.schema import EXPLAINABILITY_MASK

#: Treatments of the target pixels whose projection leaves the source image (``view_synthesis_l1``).
OUT_OF_VIEW = ("mid_grey", "exclude")
#: The TF original samples 0 outside its [-1, 1] images, i.e. mid grey on [0, 1] images.
MID_GREY = 0.5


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
    ``pixel_scale * mean_c |warped - ("color", 0, s)|`` per pixel where the warp is valid (the target pixel
    projects inside the source image, in front of its camera) and the ``out_of_view`` error elsewhere (below),
    times the explainability mask ``("exp_mask", f, s)`` when ``use_explainability``; it is averaged over all
    pixels and **summed** over sources and scales (no per-scale weight), times ``weight``.

    Reference scale: both references compute the L1 on images mapped to [-1, 1] (``2 x - 1``: the TF
    original's ``preprocess_image``, the PyTorch port's ``Normalize(0.5, 0.5)``), i.e. on twice the [0, 1]
    difference; ``pixel_scale = 2`` reproduces that, so the paper's smoothness 0.5, explainability 0.2 and
    lambda_w = 7 keep their balance against this term. ``pixel_scale = 1`` is the L1 on [0, 1] images.

    Out-of-view pixels (``out_of_view``), i.e. where the warp's validity mask is 0 (the projection leaves the
    source image, or lands behind its camera):

    * ``mid_grey`` (default, the TF original): the error is that of a sample of 0 on the [-1, 1] images, i.e.
      ``pixel_scale * mean_c |0.5 - ("color", 0, s)|`` on [0, 1] images. It counts in the mean and is weighted
      by the explainability mask, so the mask gets the gradient ``pixel_scale * mean_c |0.5 - target| / n``
      there (n = the pixels of that mean) and learns to switch off at the image borders, as in the original;
      the error itself depends on the target image only, so depth and pose get no gradient there (the
      original's sampler returns 0 with zero gradient outside the image).
    * ``exclude`` (the PyTorch port, ``inverse_warp``'s ``valid_points``): the error is 0 there, and the
      mask gets no gradient from this term there.

    Depth and pose gradients are the same under both. Remaining difference from both references: the validity
    test accepts the half-pixel band outside the border pixel centres (``-0.5 <= u <= W - 0.5``, sampled with
    border padding there; the port stops at ``0 <= u <= W - 1``, the original's sampler at ``0 <= u < W - 1``),
    and points behind the source camera are invalid here, where the port clamps their depth to 1e-3.

    Args:
        weight: multiplier of the total.
        use_explainability: multiply the error by the pose network's explainability masks.
        pixel_scale: factor of the per-pixel L1; 2 (the references' [-1, 1] images) or 1 ([0, 1]).
        align_corners: pixel normalisation of the warp (see ``plgin_train.geometry.camera``); True is exact.
        out_of_view: ``mid_grey`` (the TF original) or ``exclude`` (the PyTorch port); see above.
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
        out_of_view: str = "mid_grey",
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        if out_of_view not in OUT_OF_VIEW:
            raise ValueError(f"view_synthesis_l1: out_of_view must be one of {OUT_OF_VIEW}, got {out_of_view!r}")
        self.out_of_view = out_of_view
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
            if self.out_of_view == "mid_grey":
                # The target image carries no gradient, so this term trains only the mask (if any).
                grey = self.pixel_scale * (MID_GREY - view.target).abs().mean(1, keepdim=True)
                error = error + grey * (1 - view.valid)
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

    ``weight * sum_{s, f} mean(-log sigmoid(("exp_logit", f, s)))``, which keeps the masks from collapsing to 0
    (the trivial minimiser of the masked view-synthesis loss). Computed from the logit with ``logsigmoid``, as
    the TF original's softmax cross-entropy on logits (for the 2-class softmax, ``-log softmax(l)_1 =
    -log sigmoid(l_1 - l_0)``): finite for every logit and with the gradient ``-(1 - sigmoid(z))`` per pixel
    (divided by the pixels of the mean), which does not vanish however saturated the mask; a log of the
    clamped sigmoid would be flat below the clamp.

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
                logit = fetch(outputs, ("exp_logit", f, scale), "outputs", "explainability")
                terms.append(-F.logsigmoid(logit).mean())
        return {"explainability": torch.stack(terms).sum() * self.weight}
