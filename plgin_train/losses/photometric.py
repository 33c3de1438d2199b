"""monodepth2's photometric reprojection loss: SSIM + L1, per-pixel minimum over sources and auto-masking.

Functional maths (``ssim``, ``photometric_error``, ``min_reprojection``) is separate from the registered module
``ReprojectionLoss`` so that each piece can be checked on hand-made tensors.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

from plgin_train.geometry.camera import warp_image
from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import check_scales, fetch, fetch_intrinsics, source_frames, ssim_valid
from plgin_train.schema import FULL_RES_DEPTH


def reflect_pad1(x: Tensor) -> Tensor:
    """``x`` (..., C, H, W) reflection-padded by one pixel on each side of its last two dimensions."""
    flat = x.reshape(-1, *x.shape[-3:])
    padded = F.pad(flat, (1, 1, 1, 1), mode="reflect")
    return padded.reshape(*x.shape[:-2], *padded.shape[-2:])


def ssim(x: Tensor, y: Tensor) -> Tensor:
    """Per-pixel SSIM dissimilarity on 3x3 windows.

    Local means and (co)variances are 3x3 window means over inputs reflection-padded by one pixel
    (``ssim_valid`` of the padded images), so the output keeps the input size. Leading dimensions broadcast
    as in ``ssim_valid`` (S images against one target of leading size 1).

    Args:
        x: (..., C, H, W) image in [0, 1], e.g. (B, C, H, W).
        y: (..., C, H, W) image in [0, 1], broadcastable with ``x``.

    Returns:
        (..., C, H, W) ``clamp((1 - SSIM) / 2, 0, 1)``: 0 for identical images.
    """
    if x.dim() < 3 or x.dim() != y.dim() or x.shape[-3:] != y.shape[-3:]:
        raise ValueError(
            f"ssim: x and y must be (..., C, H, W) images of one size, got {tuple(x.shape)}, {tuple(y.shape)}"
        )
    return ssim_valid(reflect_pad1(x), reflect_pad1(y))


def photometric_error(pred: Tensor, target: Tensor, ssim_weight: float = 0.85) -> Tensor:
    """monodepth2's per-pixel photometric error ``w * mean_c(ssim) + (1 - w) * mean_c(|pred - target|)``.

    Args:
        pred: (..., C, H, W) reconstructed (warped) images, e.g. (B, C, H, W) or (S, B, C, H, W).
        target: (..., C, H, W) target image, broadcastable with ``pred`` (e.g. (1, B, C, H, W) for S images).
        ssim_weight: ``w``, the weight of the SSIM term.

    Returns:
        (..., 1, H, W) error, the broadcast shape with one channel.
    """
    l1 = (pred - target).abs().mean(-3, keepdim=True)
    if ssim_weight == 0:
        return l1
    return ssim_weight * ssim(pred, target).mean(-3, keepdim=True) + (1 - ssim_weight) * l1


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

        # Every (scale, source) warp in one batched call, scale-major: depths repeat over sources, sources and
        # poses over scales. The photometric errors against the one target then share its window statistics.
        n_sources = len(self.source_ids)
        depths = []
        for scale in self.scales:
            depth = fetch(outputs, ("depth_full", 0, scale), "outputs", owner)
            if depth.shape[2:] != target.shape[2:]:
                raise ValueError(
                    f"{owner}: outputs[('depth_full', 0, {scale})] has size {tuple(depth.shape[2:])}, "
                    f"the target image {tuple(target.shape[2:])}"
                )
            depths.append(depth)
        n_pairs = len(self.scales) * n_sources
        batch_size = target.shape[0]
        source_stack = torch.cat([sources[f] for f in self.source_ids])
        pose_stack = torch.cat([poses[f] for f in self.source_ids])
        warped, _ = warp_image(
            source_stack.repeat(len(self.scales), 1, 1, 1),
            torch.cat([depth.repeat(n_sources, 1, 1, 1) for depth in depths]),
            pose_stack.repeat(len(self.scales), 1, 1),
            K.repeat(n_pairs, 1, 1),
            inv_K.repeat(n_pairs, 1, 1),
            self.align_corners,
            "border",
        )
        warped = warped.unflatten(0, (n_pairs, batch_size))
        # (n_scales * S, B, 1, H, W) -> per scale (B, S, H, W), the sources in self.source_ids order.
        errors = photometric_error(warped, target.unsqueeze(0), self.ssim_weight).squeeze(2)
        errors = errors.unflatten(0, (len(self.scales), n_sources)).transpose(1, 2)

        identity = None
        if self.automask:
            unwarped = source_stack.unflatten(0, (n_sources, batch_size))
            identity = photometric_error(unwarped, target.unsqueeze(0), self.ssim_weight).squeeze(2)
            # contiguous: randn_like follows the strides, so a transposed view would get the tie-break noise
            # in another order than the (B, S, H, W) tensor of the per-pair computation
            identity = identity.transpose(0, 1).contiguous()

        finest = min(self.scales)
        per_scale = []
        for index, scale in enumerate(self.scales):
            loss_map, automask = min_reprojection(errors[index], identity, self.tie_break_noise, self.avg_reprojection)
            per_scale.append(loss_map.mean())
            if scale == finest:
                logged_mask = automask.detach()
                logged_warp = warped[index * n_sources, :].detach()
        total = torch.stack(per_scale).mean() * self.weight
        return {"photometric": total, "_automask": logged_mask, "_warped": logged_warp}
