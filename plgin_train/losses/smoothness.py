"""Disparity smoothness: monodepth2's edge-aware first-order term and Zhou et al.'s second-order term."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from plgin_train.losses.build import LOSSES, Loss
from plgin_train.losses.common import check_scales, fetch
from plgin_train.schema import DEPTH_ALL_FRAMES

#: Keeps the mean normalisation finite for an all-zero disparity.
MEAN_NORMALIZE_EPS = 1e-7


def _dx(t: Tensor) -> Tensor:
    """Forward difference along the width: (B, C, H, W) -> (B, C, H, W - 1)."""
    return t[:, :, :, 1:] - t[:, :, :, :-1]


def _dy(t: Tensor) -> Tensor:
    """Forward difference along the height: (B, C, H, W) -> (B, C, H - 1, W)."""
    return t[:, :, 1:, :] - t[:, :, :-1, :]


def _check_disp(disp: Tensor, where: str) -> None:
    if disp.dim() != 4 or disp.shape[1] != 1:
        raise ValueError(f"{where}: disp must have shape (B, 1, H, W), got {tuple(disp.shape)}")


def edge_aware_smoothness(disp: Tensor, image: Tensor) -> Tensor:
    """First-order disparity gradients, down-weighted at image edges.

    ``mean(|dx d| exp(-mean_c |dx I|)) + mean(|dy d| exp(-mean_c |dy I|))`` with forward differences.

    Args:
        disp: (B, 1, H, W) disparity (monodepth2 passes it divided by its spatial mean).
        image: (B, C, H, W) image at the same resolution.

    Returns:
        Scalar.
    """
    _check_disp(disp, "edge_aware_smoothness")
    if image.dim() != 4 or image.shape[0] != disp.shape[0] or image.shape[2:] != disp.shape[2:]:
        raise ValueError(
            f"edge_aware_smoothness: image {tuple(image.shape)} does not match disp {tuple(disp.shape)} "
            "(same batch and spatial size needed)"
        )
    weight_x = torch.exp(-_dx(image).abs().mean(1, keepdim=True))
    weight_y = torch.exp(-_dy(image).abs().mean(1, keepdim=True))
    return (_dx(disp).abs() * weight_x).mean() + (_dy(disp).abs() * weight_y).mean()


def second_order_smoothness(disp: Tensor) -> Tensor:
    """Zhou et al.'s second-order smoothness ``mean|dxx| + mean|dxy| + mean|dyx| + mean|dyy|``.

    The mixed terms ``dxy`` and ``dyx`` are equal for forward differences; both are kept, as in the paper's
    code, so the weight means the same thing as there.

    Args:
        disp: (B, 1, H, W) disparity, at least 3x3.

    Returns:
        Scalar.
    """
    _check_disp(disp, "second_order_smoothness")
    if disp.shape[2] < 3 or disp.shape[3] < 3:
        raise ValueError(f"second_order_smoothness: disp must be at least 3x3, got {tuple(disp.shape[2:])}")
    dx, dy = _dx(disp), _dy(disp)
    return _dx(dx).abs().mean() + _dy(dx).abs().mean() + _dx(dy).abs().mean() + _dy(dy).abs().mean()


@LOSSES.register("edge_aware_smoothness")
class EdgeAwareSmoothness(Loss):
    """monodepth2's smoothness term, on the target disparity or on every frame's.

    Per scale ``s`` and frame ``f``: ``edge_aware_smoothness(d, ("color", f, s))`` with ``d = ("disp", f, s)``,
    divided by its per-image spatial mean when ``mean_normalize`` (so the term cannot be lowered by shrinking
    the disparity), multiplied by ``weight / 2^s`` when ``scale_decay``. The frames' terms are **summed**
    (``all_frames``: every frame of ``frame_ids``, as vid2depth's ``build_loss`` does for each image of its
    sequence; otherwise frame 0 only) and the result is the mean over scales. With frame 0 only this matches
    monodepth2, whose total is the mean over scales of ``photometric_s + 1e-3 / 2^s * smooth_s``.

    Args:
        weight: multiplier (of scale 0 when ``scale_decay``).
        mean_normalize: divide each disparity map by its spatial mean (+1e-7) first.
        scale_decay: weight scale ``s`` by ``1 / 2^s``.
        all_frames: sum the term over every frame of ``frame_ids`` (needs depth for every frame).
        frame_ids: frame offsets of the sample (used with ``all_frames``).
        scales: scales of the disparity pyramid used.
    """

    def __init__(
        self,
        *,
        weight: float = 1e-3,
        mean_normalize: bool = True,
        scale_decay: bool = True,
        all_frames: bool = False,
        frame_ids: Sequence[int] = (0, -1, 1),
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        self.scales = check_scales(scales, "edge_aware_smoothness")
        self.weight = weight
        self.mean_normalize = mean_normalize
        self.scale_decay = scale_decay
        self.frames = list(dict.fromkeys([0, *frame_ids])) if all_frames else [0]
        # The requirement depends on a constructor argument, so the instance attribute shadows the class one.
        self.needs = frozenset({DEPTH_ALL_FRAMES}) if all_frames else frozenset()

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"smoothness": weighted scalar}``."""
        terms = []
        for scale in self.scales:
            scale_weight = self.weight / 2**scale if self.scale_decay else self.weight
            for f in self.frames:
                disp = fetch(outputs, ("disp", f, scale), "outputs", "edge_aware_smoothness")
                image = fetch(batch, ("color", f, scale), "batch", "edge_aware_smoothness")
                if self.mean_normalize:
                    disp = disp / (disp.mean(dim=(2, 3), keepdim=True) + MEAN_NORMALIZE_EPS)
                terms.append(scale_weight * edge_aware_smoothness(disp, image))
        return {"smoothness": torch.stack(terms).sum() / len(self.scales)}


@LOSSES.register("second_order_smoothness")
class SecondOrderSmoothness(Loss):
    """Zhou et al.'s smoothness: ``sum_s weight / 2^s * second_order_smoothness(("disp", 0, s))``.

    Scales are summed, not averaged, as in Zhou et al.

    Args:
        weight: multiplier of scale 0.
        scales: scales of the disparity pyramid used.
    """

    def __init__(self, *, weight: float = 0.5, scales: Sequence[int] = (0, 1, 2, 3)) -> None:
        super().__init__()
        self.scales = check_scales(scales, "second_order_smoothness")
        self.weight = weight

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"smoothness": weighted scalar}``."""
        terms = []
        for scale in self.scales:
            disp = fetch(outputs, ("disp", 0, scale), "outputs", "second_order_smoothness")
            terms.append(self.weight / 2**scale * second_order_smoothness(disp))
        return {"smoothness": torch.stack(terms).sum()}
