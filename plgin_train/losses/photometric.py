"""monodepth2's photometric reprojection loss: SSIM + L1, per-pixel minimum over sources and auto-masking.

Functional maths (``ssim``, ``photometric_error``, ``min_reprojection``) is separate from the registered module
``ReprojectionLoss`` so that each piece can be checked on hand-made tensors.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from plgin_train.geometry.camera import warp_image
from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import check_scales, fetch, fetch_intrinsics, source_frames, ssim_valid
from plgin_train.schema import FULL_RES_DEPTH


def ssim(x: Tensor, y: Tensor) -> Tensor:
    """Per-pixel SSIM dissimilarity on 3x3 windows.

    Local means and (co)variances are 3x3 average pools over inputs reflection-padded by one pixel
    (``ssim_valid`` of the padded images), so the output keeps the input size.

    Args:
        x: (B, C, H, W) image in [0, 1].
        y: (B, C, H, W) image in [0, 1].

    Returns:
        (B, C, H, W) ``clamp((1 - SSIM) / 2, 0, 1)``: 0 for identical images.
    """
    if x.shape != y.shape or x.dim() != 4:
        raise ValueError(f"ssim: x and y must be (B, C, H, W) of one shape, got {tuple(x.shape)}, {tuple(y.shape)}")
    return ssim_valid(F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect"))


def photometric_error(pred: Tensor, target: Tensor, ssim_weight: float = 0.85) -> Tensor:
    """monodepth2's per-pixel photometric error ``w * mean_c(ssim) + (1 - w) * mean_c(|pred - target|)``.

    Args:
        pred: (B, C, H, W) reconstructed (warped) image.
        target: (B, C, H, W) target image.
        ssim_weight: ``w``, the weight of the SSIM term.

    Returns:
        (B, 1, H, W) error.
    """
    l1 = (pred - target).abs().mean(1, keepdim=True)
    if ssim_weight == 0:
        return l1
    return ssim_weight * ssim(pred, target).mean(1, keepdim=True) + (1 - ssim_weight) * l1


def min_reprojection(
    reprojection: Tensor,
    identity: Tensor | None = None,
    noise_std: float = 0.0,
    average: bool = False,
) -> tuple[Tensor, Tensor]:
    """Per-pixel minimum reprojection with monodepth2's auto-masking folded into the same minimum.

    The identity errors (unwarped source vs target) are put in front of the reprojection errors and one
    per-pixel minimum is taken over all of them: pixels where an unwarped source already explains the target
    better (static camera, objects moving with the camera) take the identity value, which carries no gradient
    to depth or pose, and are thereby masked out. Exact ties go to the identity term (``torch.min`` returns the
    first minimal index); ``noise_std * N(0, 1)`` noise on the identity errors breaks them at random, drawn from
    torch's global generator so that a seeded run is reproducible.

    Args:
        reprojection: (B, S, H, W) errors of the S warped sources.
        identity: (B, S', H, W) errors of the unwarped sources, or None to disable auto-masking.
        noise_std: standard deviation of the tie-break noise added to ``identity``.
        average: monodepth2's ``avg_reprojection``: average the reprojection errors over sources, and the
            identity errors likewise, so the minimum is between the two averages (monodepth2
            ``trainer.py::compute_losses``; the tie-break noise is added after averaging, as there).

    Returns:
        loss_map: (B, 1, H, W) per-pixel loss.
        automask: (B, 1, H, W) 1 where a reprojection term won the minimum, 0 where an identity term did;
        all ones when ``identity`` is None. Same dtype as ``reprojection``.
    """
    if reprojection.dim() != 4:
        raise ValueError(f"min_reprojection: reprojection must be (B, S, H, W), got {tuple(reprojection.shape)}")
    if average:
        reprojection = reprojection.mean(1, keepdim=True)
    if identity is None:
        return reprojection.min(1, keepdim=True).values, torch.ones_like(reprojection[:, :1])
    batch_and_size = (reprojection.shape[0], *reprojection.shape[2:])
    if identity.dim() != 4 or (identity.shape[0], *identity.shape[2:]) != batch_and_size:
        raise ValueError(
            f"min_reprojection: identity {tuple(identity.shape)} does not match the batch and size of "
            f"reprojection {tuple(reprojection.shape)}"
        )
    if average:
        identity = identity.mean(1, keepdim=True)
    if noise_std > 0:
        identity = identity + noise_std * torch.randn_like(identity)
    loss_map, index = torch.cat([identity, reprojection], dim=1).min(1, keepdim=True)
    automask = (index >= identity.shape[1]).to(reprojection.dtype)
    return loss_map, automask


@LOSSES.register("monodepth2_photometric")
class ReprojectionLoss(Loss):
    """monodepth2's multi-scale minimum reprojection loss with auto-masking.

    At every scale ``s`` the depth ``("depth_full", 0, s)`` (that scale's disparity upsampled to full
    resolution, then converted) warps each full-resolution source ``("color", f, 0)`` into the target with
    ``("T", 0, f)`` and the scale-0 intrinsics, bilinearly with border padding. The per-pixel photometric
    errors against the un-augmented target ``("color", 0, 0)`` go through ``min_reprojection``; the loss of a
    scale is the mean of its loss map, and the total is the mean over scales times ``weight``.

    Args:
        weight: multiplier of the total.
        ssim_weight: weight of SSIM against L1 in the photometric error.
        automask: compete with the identity (unwarped) errors, masking static pixels.
        avg_reprojection: average the reprojection errors over sources instead of their minimum (and the
            identity errors too, as monodepth2 does).
        tie_break_noise: standard deviation of the noise added to identity errors (global torch RNG).
        align_corners: pixel normalisation of the warp (see ``plgin_train.geometry.camera``); True is exact.
        frame_ids: frame offsets of the sample; every non-zero one is a source.
        scales: scales whose depth is used.
    """

    needs = frozenset({FULL_RES_DEPTH})

    def __init__(
        self,
        *,
        weight: float = 1.0,
        ssim_weight: float = 0.85,
        automask: bool = True,
        avg_reprojection: bool = False,
        tie_break_noise: float = 1e-5,
        align_corners: bool = True,
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        self.source_ids = source_frames(frame_ids, "monodepth2_photometric")
        self.scales = check_scales(scales, "monodepth2_photometric")
        if not 0.0 <= ssim_weight <= 1.0:
            raise ValueError(f"monodepth2_photometric: ssim_weight must be in [0, 1], got {ssim_weight}")
        if tie_break_noise < 0:
            raise ValueError(f"monodepth2_photometric: tie_break_noise must be >= 0, got {tie_break_noise}")
        self.weight = weight
        self.ssim_weight = ssim_weight
        self.automask = automask
        self.avg_reprojection = avg_reprojection
        self.tie_break_noise = tie_break_noise
        self.align_corners = align_corners

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Compute the loss.

        Returns:
            ``photometric``: weighted scalar total; ``_automask``: (B, 1, H, W) automask of the finest scale;
            ``_warped``: (B, 3, H, W) first source warped with the finest scale's depth (both detached).
        """
        owner = "monodepth2_photometric"
        target = fetch(batch, ("color", 0, 0), "batch", owner)
        K, inv_K = fetch_intrinsics(batch, outputs, 0, owner)
        sources = {f: fetch(batch, ("color", f, 0), "batch", owner) for f in self.source_ids}
        poses = {f: fetch(outputs, ("T", 0, f), "outputs", owner) for f in self.source_ids}

        identity = None
        if self.automask:
            identity = torch.cat([photometric_error(sources[f], target, self.ssim_weight) for f in self.source_ids], 1)

        finest = min(self.scales)
        per_scale = []
        for scale in self.scales:
            depth = fetch(outputs, ("depth_full", 0, scale), "outputs", owner)
            if depth.shape[2:] != target.shape[2:]:
                raise ValueError(
                    f"{owner}: outputs[('depth_full', 0, {scale})] has size {tuple(depth.shape[2:])}, "
                    f"the target image {tuple(target.shape[2:])}"
                )
            warped = {
                f: warp_image(sources[f], depth, poses[f], K, inv_K, self.align_corners, "border")[0]
                for f in self.source_ids
            }
            errors = [photometric_error(warped[f], target, self.ssim_weight) for f in self.source_ids]
            reprojection = torch.cat(errors, dim=1)
            loss_map, automask = min_reprojection(reprojection, identity, self.tie_break_noise, self.avg_reprojection)
            per_scale.append(loss_map.mean())
            if scale == finest:
                logged_mask = automask.detach()
                logged_warp = warped[self.source_ids[0]].detach()
        total = torch.stack(per_scale).mean() * self.weight
        return {"photometric": total, "_automask": logged_mask, "_warped": logged_warp}
