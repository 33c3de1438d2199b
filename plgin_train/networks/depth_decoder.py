"""monodepth2's depth decoder: a U-Net decoder with sigmoid disparity heads at several scales.

Decoder channels ``[16, 32, 64, 128, 256]``. For stage ``i = 4 .. 0``:
``x = ConvBlock(x -> dec[i])`` (``x`` starts as ``f4``), nearest-neighbour x2 upsampling, concatenation of
the encoder skip ``f[i-1]`` when ``i > 0``, ``x = ConvBlock(-> dec[i])``, and when ``i`` is an output scale
``disp_i = sigmoid(Conv3x3(x -> num_output_channels))`` at ``1 / 2^i`` of the input resolution.

``ConvBlock`` is reflection padding 1 + 3x3 convolution + ELU; ``Conv3x3`` is reflection padding 1 + 3x3
convolution. With a ResNet18 encoder the decoder has 3,152,724 parameters.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: Channels of decoder stages 0 .. 4.
DECODER_CHANNELS = (16, 32, 64, 128, 256)


class Conv3x3(nn.Sequential):
    """Reflection padding 1 + 3x3 convolution (same spatial size)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(nn.ReflectionPad2d(1), nn.Conv2d(in_channels, out_channels, kernel_size=3))


class ConvBlock(nn.Sequential):
    """``Conv3x3`` followed by ELU."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(Conv3x3(in_channels, out_channels), nn.ELU(inplace=True))


class DepthDecoder(nn.Module):
    """Multi-scale disparity decoder (see the module docstring).

    Args:
        num_ch_enc: channels of the encoder features ``f0 .. f4``.
        scales: stages in 0..4 that output a disparity.
        num_output_channels: channels of each disparity map.
        use_skips: concatenate the encoder skips ``f[i-1]``.
    """

    def __init__(
        self,
        num_ch_enc: Sequence[int],
        scales: Sequence[int] = (0, 1, 2, 3),
        num_output_channels: int = 1,
        use_skips: bool = True,
    ) -> None:
        super().__init__()
        if len(num_ch_enc) != len(DECODER_CHANNELS):
            raise ValueError(f"num_ch_enc must list {len(DECODER_CHANNELS)} encoder channels, got {list(num_ch_enc)}")
        if not scales or any(s not in range(len(DECODER_CHANNELS)) for s in scales):
            raise ValueError(f"scales must be a non-empty subset of 0..{len(DECODER_CHANNELS) - 1}, got {list(scales)}")
        self.num_ch_enc = list(num_ch_enc)
        self.scales = sorted(set(scales))
        self.use_skips = use_skips
        self.pre_upsample = nn.ModuleList()
        self.post_upsample = nn.ModuleList()
        for i in range(len(DECODER_CHANNELS)):
            in_channels = self.num_ch_enc[-1] if i == len(DECODER_CHANNELS) - 1 else DECODER_CHANNELS[i + 1]
            skip_channels = self.num_ch_enc[i - 1] if use_skips and i > 0 else 0
            self.pre_upsample.append(ConvBlock(in_channels, DECODER_CHANNELS[i]))
            self.post_upsample.append(ConvBlock(DECODER_CHANNELS[i] + skip_channels, DECODER_CHANNELS[i]))
        self.disp_heads = nn.ModuleDict(
            {str(s): Conv3x3(DECODER_CHANNELS[s], num_output_channels) for s in self.scales}
        )

    def forward(self, features: Sequence[Tensor]) -> dict[int, Tensor]:
        """Disparities from an encoder feature pyramid.

        Args:
            features: ``[f0, .., f4]``; ``f_i`` is (B, num_ch_enc[i], H / 2^(i+1), W / 2^(i+1)).

        Returns:
            ``{s: disp}`` with disp (B, num_output_channels, H / 2^s, W / 2^s) in (0, 1) for every scale.
        """
        if len(features) != len(DECODER_CHANNELS):
            raise ValueError(f"DepthDecoder expects {len(DECODER_CHANNELS)} feature maps, got {len(features)}")
        disps: dict[int, Tensor] = {}
        x = features[-1]
        for i in reversed(range(len(DECODER_CHANNELS))):
            x = F.interpolate(self.pre_upsample[i](x), scale_factor=2, mode="nearest")
            if self.use_skips and i > 0:
                x = torch.cat([x, features[i - 1]], dim=1)
            x = self.post_upsample[i](x)
            if i in self.scales:
                disps[i] = torch.sigmoid(self.disp_heads[str(i)](x))
        return disps
