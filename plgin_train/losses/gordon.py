"""Gordon et al. 2019 ("Depth from videos in the wild"): photometric loss, smoothness, motion cycle consistency.

Each term follows ``depth_from_video_in_the_wild`` (``consistency_losses.py`` and ``model.py``); their depth
consistency term is ``depth_consistency.py``. Weights (the defaults of its ``train.py`` flags): L1 0.85, SSIM 3.0
on half the weighted SSIM dissimilarity, smoothness 1e-2, rotation cycle 1e-3, translation cycle 1e-2.

For an ordered pair "frame a reconstructed from frame b" (a's depth moved into camera b with ``("T", a, b)``,
``warp_depth``): ``valid`` = a's point lands inside image b in front of camera b; ``closer`` = valid and in
front of b's own depth sampled there (``z' < D_b_res``), the occlusion-aware mask of the paper.

* L1: ``mean(|I_b_res - I_a| * closer)`` over pixels and channels.
* SSIM: ``weighted_ssim`` of ``I_b_res`` and ``I_a`` with ``c1 = inf`` (the luminance factor dropped),
  ``c2 = 9e-6`` and the depth-proximity weight ``w = M / (d^2 + M) * valid`` (``d = D_b_res - z'``,
  ``M`` = the mean of ``d^2`` over the closer pixels of the image, ``+ 1e-4``; no gradient): windows are
  weighted by their pooled ``w``, so structure is only demanded where the two surfaces agree.
* Smoothness: edge-aware first-order smoothness of the mean-normalised inverse depth of every frame, summed.
* Cycle: rotation ``mean((R_c - I)^2) / (mean((R_ab - I)^2) + mean((R_ba - I)^2))`` (normalised by the
  rotations' own size, so that it does not drive them to zero) and translation
  ``|t_c|^2 / (|t_ab|^2 + |t_ba|^2)`` weighted by the fraction of closer pixels, for both orders of each pair.

Gordon et al.'s motion-field smoothing (1e-3) regularises their per-pixel object-motion field, which the
rigid-pose models of this package do not predict, so it has no counterpart here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import (
    box_mean3,
    check_frame_ids,
    check_scales,
    fetch,
    fetch_intrinsics,
    reconstruct_pairs,
    source_frames,
)
from plgin_train.losses.depth_consistency import warp_depth
from plgin_train.losses.smoothness import MEAN_NORMALIZE_EPS, edge_aware_smoothness
from plgin_train.losses.vid2depth import check_l1_ssim_weights
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS

#: Gordon et al.'s SSIM weight multiplies half the SSIM dissimilarity ``clip((1 - SSIM) / 2, 0, 1)``.
SSIM_HALF = 0.5
#: Their SSIM stabilisers: ``c1 = inf`` drops the luminance factor, ``c2`` regularises the contrast one.
GORDON_SSIM_C1 = math.inf
GORDON_SSIM_C2 = 9e-6
#: Added to the pixel weights inside the weighted 3x3 moments, and to their pooled sum.
SSIM_WEIGHT_EPS = 0.01
#: Added to the closer-pixel count of the second moment of the depth error, and to the moment itself.
PROXIMITY_COUNT_EPS = 1.0
PROXIMITY_MOMENT_EPS = 1e-4
#: Keeps the normalised cycle errors finite when both motions are the identity.
CYCLE_EPS = 1e-24


def weighted_ssim(
    x: Tensor,
    y: Tensor,
    weight: Tensor,
    c1: float = GORDON_SSIM_C1,
    c2: float = GORDON_SSIM_C2,
    weight_epsilon: float = SSIM_WEIGHT_EPS,
) -> tuple[Tensor, Tensor]:
    """SSIM dissimilarity on 3x3 valid windows whose moments weight each pixel by ``weight + weight_epsilon``.

    ``E_w[z] = avgpool3(z (w + e)) / (avgpool3(w) + e)`` (a normalised weighted mean over the window);
    ``mu``, ``sigma`` are those moments of ``x`` and ``y``; ``SSIM = (2 mu_x mu_y + c1)(2 sigma_xy + c2) /
    ((mu_x^2 + mu_y^2 + c1)(sigma_x + sigma_y + c2))``, where an infinite ``c1`` (``c2``) drops the luminance
    (contrast-structure) factor.

    Args:
        x: (B, C, H, W) image.
        y: (B, C, H, W) image.
        weight: (B, 1, H, W) non-negative pixel weights.
        c1: luminance stabiliser (``inf`` = no luminance factor).
        c2: contrast stabiliser (``inf`` = no contrast-structure factor).
        weight_epsilon: added to the weights.

    Returns:
        dissimilarity: (B, C, H - 2, W - 2) ``clip((1 - SSIM) / 2, 0, 1)``; entry (i, j) is the window
        centred on pixel (i + 1, j + 1).
        pooled_weight: (B, 1, H - 2, W - 2) ``avgpool3(weight)``, how much each window should count.
    """
    if math.isinf(c1) and math.isinf(c2):
        raise ValueError("weighted_ssim: c1 and c2 are both infinite, which makes the SSIM identically 1")
    if x.dim() != 4 or x.shape != y.shape:
        raise ValueError(
            f"weighted_ssim: x and y must be (B, C, H, W) of one shape, got {tuple(x.shape)}, {tuple(y.shape)}"
        )
    if weight.dim() != 4 or weight.shape[1] != 1 or weight.shape[0] != x.shape[0] or weight.shape[2:] != x.shape[2:]:
        raise ValueError(
            f"weighted_ssim: weight must be (B, 1, H, W) matching {tuple(x.shape)}, got {tuple(weight.shape)}"
        )
    if x.shape[2] < 3 or x.shape[3] < 3:
        raise ValueError(f"weighted_ssim: images must be at least 3x3, got {tuple(x.shape[2:])}")
    pooled_weight = box_mean3(weight)
    shifted = weight + weight_epsilon
    inverse_pooled = 1.0 / (pooled_weight + weight_epsilon)

    def weighted_mean(z: Tensor) -> Tensor:
        return box_mean3(z * shifted) * inverse_pooled

    mu_x, mu_y = weighted_mean(x), weighted_mean(y)
    sigma_x = weighted_mean(x * x) - mu_x * mu_x
    sigma_y = weighted_mean(y * y) - mu_y * mu_y
    sigma_xy = weighted_mean(x * y) - mu_x * mu_y
    if math.isinf(c1):
        numerator, denominator = 2 * sigma_xy + c2, sigma_x + sigma_y + c2
    elif math.isinf(c2):
        numerator, denominator = 2 * mu_x * mu_y + c1, mu_x * mu_x + mu_y * mu_y + c1
    else:
        numerator = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
        denominator = (mu_x * mu_x + mu_y * mu_y + c1) * (sigma_x + sigma_y + c2)
    return torch.clamp((1 - numerator / denominator) / 2, 0, 1), pooled_weight


def depth_proximity_weight(resampled: Tensor, z: Tensor, valid: Tensor, closer: Tensor) -> Tensor:
    """Gordon et al.'s SSIM weight: near 1 where the two depths agree within their typical mismatch.

    ``d = resampled - z``; ``M = sum(d^2 closer) / (sum(closer) + 1) + 1e-4`` per image;
    ``w = M / (d^2 + M) * valid``. No gradient flows through it (the reference stops it: otherwise the network
    can push the depths apart instead of matching the images).

    Args:
        resampled: (B, 1, H, W) the other frame's depth sampled at the projections (``D_b_res``).
        z: (B, 1, H, W) the moved points' depth in the other camera (``z'``).
        valid: (B, 1, H, W) bool, inside and in front.
        closer: (B, 1, H, W) bool, ``valid & (z' < D_b_res)``.

    Returns:
        (B, 1, H, W) weights in [0, 1].
    """
    with torch.no_grad():
        squared = (resampled - z) ** 2
        closer = closer.to(squared.dtype)
        moment = (squared * closer).sum(dim=(1, 2, 3), keepdim=True) / (
            closer.sum(dim=(1, 2, 3), keepdim=True) + PROXIMITY_COUNT_EPS
        )
        moment = moment + PROXIMITY_MOMENT_EPS
        return moment / (squared + moment) * valid.to(squared.dtype)


@LOSSES.register("gordon_photometric")
class GordonPhotometric(Loss):
    """Gordon et al.'s photometric loss: closer-masked L1 and depth-proximity-weighted SSIM (module docstring).

    For every scale ``s`` (default: the finest only, the scale Gordon et al.'s single-output network
    predicts), every source ``f`` and every direction of the pair, the target depth at that scale and the
    intrinsics (``fetch_intrinsics``: learned ones when the model predicts them) warp the other frame's
    ``("color", ., s)`` into the target (bilinear, border padding: the reference clamps the sample positions).
    Directions: ``0 <- f`` with ``("depth", 0, s)`` and ``("T", 0, f)``, and with ``both_directions`` (Gordon
    et al.) also ``f <- 0`` with ``("depth", f, s)`` and ``("T", f, 0)``. The masks and weights come from the
    target depth moved into the other camera against the other frame's depth (``warp_depth``, no gradient).

    ``total = weight * sum_{s, f, direction} (l1_weight * L1 + ssim_weight * 0.5 * SSIM)``.

    Args:
        weight: multiplier of both terms.
        l1_weight: weight of the L1 term (0.85).
        ssim_weight: weight of half the weighted SSIM dissimilarity (3.0).
        both_directions: also reconstruct each source from the target (needs ``("T", f, 0)``).
        align_corners: pixel normalisation of the warps (see ``plgin_train.geometry.camera``).
        frame_ids: frame offsets of the sample; every non-zero one is a source.
        scales: scales used, each with ``("color", f, s)``, the intrinsics and every frame's depth.
    """

    def __init__(
        self,
        *,
        weight: float = 1.0,
        l1_weight: float = 0.85,
        ssim_weight: float = 3.0,
        both_directions: bool = True,
        align_corners: bool = True,
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0,),
    ) -> None:
        super().__init__()
        self.source_ids = source_frames(frame_ids, "gordon_photometric")
        self.scales = check_scales(scales, "gordon_photometric")
        check_l1_ssim_weights(l1_weight, ssim_weight, "gordon_photometric")
        self.weight = weight
        self.l1_weight = l1_weight
        self.ssim_weight = ssim_weight
        self.both_directions = both_directions
        self.align_corners = align_corners
        # The requirement depends on constructor arguments, so the instance attribute shadows the class one.
        self.needs = frozenset({DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS} if both_directions else {DEPTH_ALL_FRAMES})

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Compute the loss.

        Returns:
            ``l1`` and ``ssim``: weighted scalars; ``_warped``: (B, 3, H, W) the first source warped into
            the target at the finest scale (detached).
        """
        owner = "gordon_photometric"
        finest = min(self.scales)
        l1_terms, ssim_terms = [], []
        pairs = [(0, f) for f in self.source_ids]
        if self.both_directions:
            pairs = [pair for f in self.source_ids for pair in ((0, f), (f, 0))]
        for view in reconstruct_pairs(batch, outputs, pairs, self.scales, self.align_corners, owner):
            other_depth = fetch(outputs, ("depth", view.other_id, view.scale), "outputs", owner)
            with torch.no_grad():
                resampled, z, valid = warp_depth(
                    other_depth, view.depth, view.pose, view.K, view.inv_K, self.align_corners
                )
                closer = valid & (z < resampled)
                proximity = depth_proximity_weight(resampled, z, valid, closer)
            l1_terms.append(((view.warped - view.target).abs() * closer.to(view.target.dtype)).mean())
            dissimilarity, pooled_weight = weighted_ssim(view.warped, view.target, proximity)
            ssim_terms.append((dissimilarity * pooled_weight).mean())
            if view.scale == finest and view.target_id == 0 and view.other_id == self.source_ids[0]:
                logged_warp = view.warped.detach()
        return {
            "l1": self.weight * self.l1_weight * torch.stack(l1_terms).sum(),
            "ssim": self.weight * self.ssim_weight * SSIM_HALF * torch.stack(ssim_terms).sum(),
            "_warped": logged_warp,
        }


@LOSSES.register("gordon_smoothness")
class GordonSmoothness(Loss):
    """Gordon et al.'s smoothness: ``weight * sum_f edge_aware_smoothness(d_f / mean(d_f), ("color", f, 0))``.

    ``d_f = 1 / ("depth", f, 0)``, the inverse depth of every frame (their ``disp = 1 / depth``), divided by its
    per-image spatial mean (+1e-7), so the term cannot be lowered by scaling the depth; summed over the frames of
    the sample, at the single (finest) scale of their network.

    Args:
        weight: multiplier (1e-2).
        frame_ids: frame offsets of the sample; each frame's depth is smoothed.
    """

    needs = frozenset({DEPTH_ALL_FRAMES})

    def __init__(self, *, weight: float = 1e-2, frame_ids: Sequence[int] = (0, -1, 1)) -> None:
        super().__init__()
        sources = check_frame_ids(frame_ids, "gordon_smoothness")
        self.frame_ids = [0, *sources]
        self.weight = weight

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"smoothness": weighted scalar}``."""
        owner = "gordon_smoothness"
        terms = []
        for f in self.frame_ids:
            disp = 1.0 / fetch(outputs, ("depth", f, 0), "outputs", owner)
            disp = disp / (disp.mean(dim=(2, 3), keepdim=True) + MEAN_NORMALIZE_EPS)
            terms.append(edge_aware_smoothness(disp, fetch(batch, ("color", f, 0), "batch", owner)))
        return {"smoothness": self.weight * torch.stack(terms).sum()}


def _check_transform(T: Tensor, name: str) -> None:
    if T.dim() != 3 or tuple(T.shape[1:]) != (4, 4):
        raise ValueError(f"pose_cycle_consistency: {name} must have shape (B, 4, 4), got {tuple(T.shape)}")


def pose_cycle_errors(T_a_to_b: Tensor, T_b_to_a: Tensor, eps: float = CYCLE_EPS) -> tuple[Tensor, Tensor]:
    """Per-sample normalised cycle errors of two motions that should be each other's inverse.

    The cycle ``C = T_b_to_a @ T_a_to_b`` maps camera-a points to camera b and back, so it should be the
    identity: ``R_c = R_ba R_ab`` and ``t_c = R_ba t_ab + t_ba``. Both errors are normalised by the motions' own
    size, as in Gordon et al.'s code, so that they only ask for opposite motions and do not favour shrinking
    them (a translation's scale is unobservable, and an unnormalised rotation term drives rotations to zero).

    Args:
        T_a_to_b: (B, 4, 4) ``("T", a, b)``.
        T_b_to_a: (B, 4, 4) ``("T", b, a)``.
        eps: added to both normalisers.

    Returns:
        rotation: (B,) ``mean((R_c - I)^2) / (mean((R_ab - I)^2) + mean((R_ba - I)^2) + eps)`` (means over the
        nine entries).
        translation: (B,) ``|t_c|^2 / (|t_ab|^2 + |t_ba|^2 + eps)``.
    """
    _check_transform(T_a_to_b, "T_a_to_b")
    _check_transform(T_b_to_a, "T_b_to_a")
    if T_a_to_b.shape[0] != T_b_to_a.shape[0]:
        raise ValueError(f"pose_cycle_consistency: batch sizes differ, {T_a_to_b.shape[0]} and {T_b_to_a.shape[0]}")
    R_ab, t_ab = T_a_to_b[:, :3, :3], T_a_to_b[:, :3, 3]
    R_ba, t_ba = T_b_to_a[:, :3, :3], T_b_to_a[:, :3, 3]
    eye = torch.eye(3, dtype=R_ab.dtype, device=R_ab.device)

    def size(R: Tensor) -> Tensor:
        return ((R - eye) ** 2).mean(dim=(-2, -1))

    rotation = size(R_ba @ R_ab) / (size(R_ab) + size(R_ba) + eps)
    t_c = (R_ba @ t_ab[..., None])[..., 0] + t_ba
    translation = (t_c**2).sum(-1) / ((t_ab**2).sum(-1) + (t_ba**2).sum(-1) + eps)
    return rotation, translation


@LOSSES.register("pose_cycle_consistency")
class PoseCycleConsistency(Loss):
    """Gordon et al.'s motion cycle consistency between ``("T", 0, f)`` and ``("T", f, 0)``.

    For every source ``f`` and both orders ``(a, b)`` of the pair (0, f) (Gordon et al. evaluate it once per
    direction of the photometric loss), ``pose_cycle_errors(("T", a, b), ("T", b, a))``:
    ``rotation_cycle = weight * rotation_weight * sum_{f, order} mean_batch(rotation)`` and
    ``translation_cycle = weight * translation_weight * sum_{f, order} mean_batch(p * translation)``, where with
    ``occlusion_mask`` ``p`` is the fraction of frame b's pixels whose points, moved into camera a with
    ``("T", b, a)``, land in front of a's depth (the ``closer`` mask that weighs their per-pixel translation
    error; no gradient), else 1. The rotation error does not depend on the order (``R_ab R_ba`` and
    ``R_ba R_ab`` are conjugate), so it counts twice per pair, as there. Only informative with
    ``model.reverse_pose: network``; with ``invert`` both terms are zero up to rounding.

    Args:
        weight: multiplier of both terms.
        rotation_weight: weight of the rotation cycle term (1e-3).
        translation_weight: weight of the translation cycle term (1e-2).
        occlusion_mask: weight the translation term by the closer fraction (needs every frame's depth).
        align_corners: pixel normalisation of the depth warp of the mask.
        frame_ids: frame offsets of the sample; every non-zero one is a source.
    """

    def __init__(
        self,
        *,
        weight: float = 1.0,
        rotation_weight: float = 1e-3,
        translation_weight: float = 1e-2,
        occlusion_mask: bool = True,
        align_corners: bool = True,
        frame_ids: Sequence[int] = (0, -1, 1),
    ) -> None:
        super().__init__()
        self.source_ids = source_frames(frame_ids, "pose_cycle_consistency")
        self.weight = weight
        self.rotation_weight = rotation_weight
        self.translation_weight = translation_weight
        self.occlusion_mask = occlusion_mask
        self.align_corners = align_corners
        self.needs = frozenset({POSE_BOTH_DIRECTIONS, DEPTH_ALL_FRAMES} if occlusion_mask else {POSE_BOTH_DIRECTIONS})

    def _closer_fraction(self, batch: dict, outputs: dict, a: int, b: int, T_b_to_a: Tensor) -> Tensor:
        """(B,) fraction of frame b's pixels that land in front of frame a's depth (no gradient)."""
        owner = "pose_cycle_consistency"
        depth_a = fetch(outputs, ("depth", a, 0), "outputs", owner)
        depth_b = fetch(outputs, ("depth", b, 0), "outputs", owner)
        K, inv_K = fetch_intrinsics(batch, outputs, 0, owner)
        with torch.no_grad():
            resampled, z, valid = warp_depth(depth_a, depth_b, T_b_to_a, K, inv_K, self.align_corners)
            return (valid & (z < resampled)).to(z.dtype).mean(dim=(1, 2, 3))

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"rotation_cycle": weighted scalar, "translation_cycle": weighted scalar}``."""
        owner = "pose_cycle_consistency"
        rotations, translations = [], []
        for f in self.source_ids:
            for a, b in ((0, f), (f, 0)):
                T_ab = fetch(outputs, ("T", a, b), "outputs", owner)
                T_ba = fetch(outputs, ("T", b, a), "outputs", owner)
                rotation, translation = pose_cycle_errors(T_ab, T_ba)
                if self.occlusion_mask:
                    translation = translation * self._closer_fraction(batch, outputs, a, b, T_ba)
                rotations.append(rotation.mean())
                translations.append(translation.mean())
        return {
            "rotation_cycle": self.weight * self.rotation_weight * torch.stack(rotations).sum(),
            "translation_cycle": self.weight * self.translation_weight * torch.stack(translations).sum(),
        }
