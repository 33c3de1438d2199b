"""Gordon et al. 2019 ("Depth from videos in the wild"): photometric loss and motion cycle consistency.

Their depth consistency term is ``depth_consistency.py``; the weights here follow REFERENCE.md section 4:
L1 0.85, SSIM 3.0 applied to half the SSIM dissimilarity, rotation cycle 1e-3, translation cycle 1e-2.
Gordon et al.'s motion-field smoothing (1e-3) regularises their per-pixel object-motion field, which the
rigid-pose models of this package do not predict, so it has no counterpart here.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import check_scales, fetch, reconstruct_pairs, source_frames
from plgin_train.losses.depth_consistency import depth_consistency_error
from plgin_train.losses.vid2depth import check_l1_ssim_weights, masked_l1_ssim
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS

#: Gordon et al.'s SSIM weight multiplies half the SSIM dissimilarity ``clip((1 - SSIM) / 2, 0, 1)``.
SSIM_HALF = 0.5
#: Keeps the normalised translation cycle error finite when both predicted translations are zero.
TRANSLATION_EPS = 1e-12


@LOSSES.register("gordon_photometric")
class GordonPhotometric(Loss):
    """Gordon et al.'s photometric loss: masked L1 and valid-window SSIM, at the given scales.

    For every scale ``s`` (default: the finest only, the scale Gordon et al.'s single-output network
    predicts), every source ``f`` and every direction of the pair, the target depth at that scale and
    ``("K", s)`` warp the other frame's ``("color", ., s)`` into the target (bilinear, border padding);
    ``masked_l1_ssim`` (``vid2depth.py``: 3x3 valid-window SSIM, mask eroded for SSIM, mean over all pixels)
    gives the two errors. Directions: ``0 <- f`` with ``("depth", 0, s)`` and ``("T", 0, f)``, and with
    ``both_directions`` also ``f <- 0`` with ``("depth", f, s)`` and ``("T", f, 0)`` (Gordon et al. use
    both orders of each pair).

    Mask: the warp's validity mask (inside the other image, in front of its camera); with
    ``occlusion_aware`` additionally Gordon et al.'s occlusion-aware ``closer`` mask, the target point lands
    in front of the other frame's depth sampled there (``depth_consistency_error``, no gradient), which drops
    target pixels hidden in the other view.

    ``total = weight * sum_{s, f, direction} (l1_weight * L1 + ssim_weight * 0.5 * SSIM)``.

    Args:
        weight: multiplier of both terms.
        l1_weight: weight of the L1 term (0.85).
        ssim_weight: weight of half the SSIM dissimilarity (3.0).
        occlusion_aware: also mask by ``closer`` (needs every frame's depth).
        both_directions: also reconstruct each source from the target (needs every frame's depth and
            ``("T", f, 0)``).
        normalize_by_valid: divide each masked map by its number of valid pixels instead of all pixels.
        align_corners: pixel normalisation of the warps (see ``plgin_train.geometry.camera``).
        frame_ids: frame offsets of the sample; every non-zero one is a source.
        scales: scales used, each with ``("color", f, s)``, ``("K", s)`` and the needed depths.
    """

    def __init__(
        self,
        *,
        weight: float = 1.0,
        l1_weight: float = 0.85,
        ssim_weight: float = 3.0,
        occlusion_aware: bool = False,
        both_directions: bool = False,
        normalize_by_valid: bool = False,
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
        self.occlusion_aware = occlusion_aware
        self.both_directions = both_directions
        self.normalize_by_valid = normalize_by_valid
        self.align_corners = align_corners
        needs = set()
        if occlusion_aware or both_directions:
            needs.add(DEPTH_ALL_FRAMES)
        if both_directions:
            needs.add(POSE_BOTH_DIRECTIONS)
        # The requirement depends on constructor arguments, so the instance attribute shadows the class one.
        self.needs = frozenset(needs)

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
            mask = view.valid
            if self.occlusion_aware:
                other_depth = fetch(outputs, ("depth", view.other_id, view.scale), "outputs", owner)
                with torch.no_grad():
                    _, closer = depth_consistency_error(
                        other_depth, view.depth, view.pose, view.K, view.inv_K, self.align_corners
                    )
                mask = mask * closer.to(mask.dtype)
            l1, ssim = masked_l1_ssim(view.warped, view.target, mask, self.normalize_by_valid)
            l1_terms.append(l1)
            ssim_terms.append(ssim)
            if view.scale == finest and view.target_id == 0 and view.other_id == self.source_ids[0]:
                logged_warp = view.warped.detach()
        return {
            "l1": self.weight * self.l1_weight * torch.stack(l1_terms).sum(),
            "ssim": self.weight * self.ssim_weight * SSIM_HALF * torch.stack(ssim_terms).sum(),
            "_warped": logged_warp,
        }


def _check_transform(T: Tensor, name: str) -> None:
    if T.dim() != 3 or tuple(T.shape[1:]) != (4, 4):
        raise ValueError(f"pose_cycle_consistency: {name} must have shape (B, 4, 4), got {tuple(T.shape)}")


def pose_cycle_errors(T_0_to_f: Tensor, T_f_to_0: Tensor, eps: float = TRANSLATION_EPS) -> tuple[Tensor, Tensor]:
    """Per-sample cycle errors of a forward and a backward motion, which should be each other's inverse.

    The cycle ``C = T_f_to_0 @ T_0_to_f`` maps camera-0 points to camera f and back, so it should be the
    identity: ``R_c = R_b R_f`` and ``t_c = R_b t_f + t_b`` (forward ``(R_f, t_f)``, backward ``(R_b, t_b)``).

    Args:
        T_0_to_f: (B, 4, 4) ``("T", 0, f)``.
        T_f_to_0: (B, 4, 4) ``("T", f, 0)``.
        eps: added to the translation normaliser.

    Returns:
        rotation: (B,) ``||R_c - I||_F^2`` (sum of the nine squared entries).
        translation: (B,) ``|t_c|^2 / (|t_f|^2 + |t_b|^2 + eps)``: normalised by the motion's own size, so
        that the term does not favour shrinking the translations (whose scale is unobservable).
    """
    _check_transform(T_0_to_f, "T_0_to_f")
    _check_transform(T_f_to_0, "T_f_to_0")
    if T_0_to_f.shape[0] != T_f_to_0.shape[0]:
        raise ValueError(
            f"pose_cycle_consistency: batch sizes differ, {T_0_to_f.shape[0]} and {T_f_to_0.shape[0]}"
        )
    R_f, t_f = T_0_to_f[:, :3, :3], T_0_to_f[:, :3, 3]
    R_b, t_b = T_f_to_0[:, :3, :3], T_f_to_0[:, :3, 3]
    eye = torch.eye(3, dtype=R_f.dtype, device=R_f.device)
    rotation = ((R_b @ R_f - eye) ** 2).sum(dim=(-2, -1))
    t_c = (R_b @ t_f[..., None])[..., 0] + t_b
    translation = (t_c**2).sum(-1) / ((t_f**2).sum(-1) + (t_b**2).sum(-1) + eps)
    return rotation, translation


@LOSSES.register("pose_cycle_consistency")
class PoseCycleConsistency(Loss):
    """Gordon et al.'s motion cycle consistency between ``("T", 0, f)`` and ``("T", f, 0)``.

    ``rotation_cycle = weight * rotation_weight * sum_f mean_b ||R_c - I||_F^2`` and
    ``translation_cycle = weight * translation_weight * sum_f mean_b |t_c|^2 / (|t_f|^2 + |t_b|^2 + eps)``
    (``pose_cycle_errors``). Only informative with ``model.reverse_pose: network`` (a second pose-network
    pass estimates the backward motion); with ``invert`` the backward motion is the exact inverse and both
    terms are zero up to rounding.

    Args:
        weight: multiplier of both terms.
        rotation_weight: weight of the rotation cycle term (1e-3).
        translation_weight: weight of the translation cycle term (1e-2).
        frame_ids: frame offsets of the sample; every non-zero one is a source.
    """

    needs = frozenset({POSE_BOTH_DIRECTIONS})

    def __init__(
        self,
        *,
        weight: float = 1.0,
        rotation_weight: float = 1e-3,
        translation_weight: float = 1e-2,
        frame_ids: Sequence[int] = (0, -1, 1),
    ) -> None:
        super().__init__()
        self.source_ids = source_frames(frame_ids, "pose_cycle_consistency")
        self.weight = weight
        self.rotation_weight = rotation_weight
        self.translation_weight = translation_weight

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"rotation_cycle": weighted scalar, "translation_cycle": weighted scalar}``."""
        owner = "pose_cycle_consistency"
        rotations, translations = [], []
        for f in self.source_ids:
            forward = fetch(outputs, ("T", 0, f), "outputs", owner)
            backward = fetch(outputs, ("T", f, 0), "outputs", owner)
            rotation, translation = pose_cycle_errors(forward, backward)
            rotations.append(rotation.mean())
            translations.append(translation.mean())
        return {
            "rotation_cycle": self.weight * self.rotation_weight * torch.stack(rotations).sum(),
            "translation_cycle": self.weight * self.translation_weight * torch.stack(translations).sum(),
        }
