"""DispNet depth network of Zhou et al. 2017 (SfMLearner), optionally with vid2depth's batch norm.

Architecture (convolutions are followed by ReLU unless stated otherwise):

* Encoder: 7 blocks ``conv{i}a`` (stride 2) + ``conv{i}b`` (stride 1), channels 32, 64, 128, 256, 512, 512,
  512, kernels 7, 5, 3, 3, 3, 3, 3, "same" padding ``(k - 1) / 2``. Block ``i`` works at ``ceil(H / 2^i)``.
* Decoder, stages 7..1: ``upconv{i}`` is a 3x3 transposed convolution with stride 2 (padding 1, output
  padding 1, so it exactly doubles the size; transposed rather than upsample + conv, as in the original),
  with 512, 512, 256, 128, 64, 32, 16 channels. Its output is cropped (top-left) to the size of the skip
  feature ``conv{i-1}b`` (the input size for stage 1), because the encoder's ``ceil`` halvings overshoot
  when a size is not a multiple of 2^7 (416 = 13 * 32: widths 13 -> 7 -> 4 give 8 -> 14 after doubling).
  ``iconv{i}`` is a 3x3 convolution over ``concat(upconv{i}, conv{i-1}b[, disp])``.
* Disparity heads after ``iconv4..iconv1``: 3x3 convolution -> ``alpha * sigmoid + beta`` at 1/8, 1/4, 1/2
  and 1 of the input. Each coarser disparity is bilinearly upsampled (``align_corners=False``) to the next
  stage's size and concatenated into its ``iconv`` (one extra input channel for ``iconv3..iconv1``).

With ``batch_norm=True`` (vid2depth's variant) every encoder and decoder convolution, the transposed ones
included, is followed by ``BatchNorm2d`` before its ReLU and loses its bias (the norm's shift replaces it);
the disparity heads keep their bias and get no norm.

Inputs in [0, 1] are normalised as ``(x - 0.5) / 0.5`` (the SfMLearner PyTorch port's data normalisation).
Weights are Xavier-uniform, biases zero (as in that port).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from plgin_train.networks.build import NETWORKS, DepthNet
from plgin_train.networks.init import xavier_init_

ENCODER_CHANNELS = (32, 64, 128, 256, 512, 512, 512)
ENCODER_KERNELS = (7, 5, 3, 3, 3, 3, 3)
#: Output channels of upconv7 .. upconv1 (and of iconv7 .. iconv1).
DECODER_CHANNELS = (512, 512, 256, 128, 64, 32, 16)
DISPNET_SCALES = (0, 1, 2, 3)


def _conv(in_channels: int, out_channels: int, kernel: int, stride: int, batch_norm: bool) -> nn.Sequential:
    """``kernel x kernel`` convolution with "same" padding, optional batch norm, ReLU."""
    layers: list[nn.Module] = [
        nn.Conv2d(in_channels, out_channels, kernel, stride=stride, padding=(kernel - 1) // 2, bias=not batch_norm)
    ]
    if batch_norm:
        layers.append(nn.BatchNorm2d(out_channels))
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def _upconv(in_channels: int, out_channels: int, batch_norm: bool) -> nn.Sequential:
    """3x3 transposed convolution, stride 2, output exactly twice the input size; optional norm; ReLU."""
    layers: list[nn.Module] = [
        nn.ConvTranspose2d(in_channels, out_channels, 3, stride=2, padding=1, output_padding=1, bias=not batch_norm)
    ]
    if batch_norm:
        layers.append(nn.BatchNorm2d(out_channels))
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def _crop_to(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Keep the top-left ``size = (h, w)`` of ``x: (B, C, H >= h, W >= w)``."""
    return x[..., : size[0], : size[1]]


@NETWORKS.register("dispnet")
class DispNet(DepthNet):
    """Zhou et al.'s DispNet (see the module docstring for the layer list).

    Args:
        batch_norm: add batch norm after every encoder/decoder convolution (vid2depth); default False (Zhou).
        alpha: disparity scale, ``disp = alpha * sigmoid(x) + beta`` (10 in both references).
        beta: minimum disparity (0.01), hence the maximum depth ``1 / beta``; must be > 0.
        scales: injected by the framework; DispNet always predicts scales 0..3, so it must be {0, 1, 2, 3}.
    """

    def __init__(
        self,
        *,
        batch_norm: bool = False,
        alpha: float = 10.0,
        beta: float = 0.01,
        scales: Sequence[int] = DISPNET_SCALES,
    ) -> None:
        super().__init__()
        if sorted(set(scales)) != list(DISPNET_SCALES) or len(scales) != len(DISPNET_SCALES):
            raise ValueError(
                f"dispnet: scales must be {DISPNET_SCALES} (DispNet always predicts disparity at 1, 1/2, 1/4 "
                f"and 1/8 of the input), got {tuple(scales)}"
            )
        if not alpha > 0:
            raise ValueError(f"dispnet: alpha must be > 0, got {alpha}")
        if not beta > 0:
            raise ValueError(f"dispnet: beta must be > 0 (depth = 1 / disp is at most 1 / beta), got {beta}")
        self.scales = DISPNET_SCALES
        self.alpha = float(alpha)
        self.beta = float(beta)

        self.encoder = nn.ModuleList()
        in_channels = 3
        for channels, kernel in zip(ENCODER_CHANNELS, ENCODER_KERNELS):
            self.encoder.append(
                nn.Sequential(
                    _conv(in_channels, channels, kernel, 2, batch_norm),
                    _conv(channels, channels, kernel, 1, batch_norm),
                )
            )
            in_channels = channels

        # Stage index j = 0..6 is decoder stage 7 - j; its skip is encoder block 5 - j (none for the last).
        self.upconvs = nn.ModuleList()
        self.iconvs = nn.ModuleList()
        self.disp_heads = nn.ModuleList()
        for j, channels in enumerate(DECODER_CHANNELS):
            skip_channels = ENCODER_CHANNELS[5 - j] if j < 6 else 0
            coarser_disp = 1 if j >= 4 else 0
            self.upconvs.append(_upconv(in_channels, channels, batch_norm))
            self.iconvs.append(_conv(channels + skip_channels + coarser_disp, channels, 3, 1, batch_norm))
            if j >= 3:
                self.disp_heads.append(nn.Conv2d(channels, 1, 3, padding=1))
            in_channels = channels

        xavier_init_(self)

    def forward(self, image: torch.Tensor) -> dict[int, torch.Tensor]:
        """Predict multi-scale disparity.

        Args:
            image: (B, 3, H, W) in [0, 1]; H and W must be multiples of 8 so every scale is exactly H / 2^s.

        Returns:
            ``{s: disp (B, 1, H / 2^s, W / 2^s)}`` for s = 0 (full resolution), 1, 2, 3; values in
            ``(beta, alpha + beta)``.
        """
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"dispnet: image must be (B, 3, H, W), got {tuple(image.shape)}")
        height, width = image.shape[-2:]
        if height % 8 or width % 8:
            raise ValueError(
                f"dispnet: image height and width must be multiples of 8 (the coarsest disparity is at 1/8), "
                f"got {height}x{width}"
            )
        x = (image - 0.5) / 0.5
        skips: list[torch.Tensor] = []
        for block in self.encoder:
            x = block(x)
            skips.append(x)

        disps: dict[int, torch.Tensor] = {}
        disp: torch.Tensor | None = None
        for j, (upconv, iconv) in enumerate(zip(self.upconvs, self.iconvs)):
            skip = skips[5 - j] if j < 6 else None
            size = (skip.shape[-2], skip.shape[-1]) if skip is not None else (height, width)
            parts = [_crop_to(upconv(x), size)]
            if skip is not None:
                parts.append(skip)
            if disp is not None:
                parts.append(F.interpolate(disp, size=size, mode="bilinear", align_corners=False))
            x = iconv(torch.cat(parts, dim=1))
            if j >= 3:
                disp = self.alpha * torch.sigmoid(self.disp_heads[j - 3](x)) + self.beta
                disps[6 - j] = disp
        return {s: disps[s] for s in self.scales}

    def disp_to_depth(self, disp: torch.Tensor) -> torch.Tensor:
        """Depth = 1 / disp (Zhou et al.), elementwise; ``disp >= beta > 0`` keeps it finite."""
        return 1.0 / disp
