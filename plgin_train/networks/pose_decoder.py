"""monodepth2's pose decoder: a small convolutional head on the deepest encoder features.

Layers: per input feature map a 1x1 squeeze convolution ``C -> 256`` + ReLU (their outputs concatenated), a
3x3 convolution ``256 n -> 256`` + ReLU, a 3x3 convolution ``256 -> 256`` + ReLU, a 1x1 convolution
``256 -> 6 k``; then the spatial mean, times 0.01, reshaped into ``k`` vectors of
``(axis-angle (3), translation (3))``. The 0.01 keeps the initial motions small (near the identity).
With ``C = 512``, ``n = k = 1`` the decoder has 1,313,030 parameters.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

#: Scale applied to the raw pose output.
POSE_SCALE = 0.01

_HIDDEN = 256


class PoseDecoder(nn.Module):
    """Axis-angle and translation from encoder features.

    Args:
        num_ch_enc: channels of the encoder features; only the last (deepest) is used.
        num_input_features: number ``n`` of feature maps given to ``forward`` (one per encoder pass).
        num_frames_to_predict_for: number ``k`` of motions predicted.
    """

    def __init__(
        self, num_ch_enc: Sequence[int], num_input_features: int = 1, num_frames_to_predict_for: int = 1
    ) -> None:
        super().__init__()
        if num_input_features < 1 or num_frames_to_predict_for < 1:
            raise ValueError(
                "num_input_features and num_frames_to_predict_for must be at least 1, got "
                f"{num_input_features} and {num_frames_to_predict_for}"
            )
        self.num_input_features = num_input_features
        self.num_frames_to_predict_for = num_frames_to_predict_for
        self.squeeze = nn.Conv2d(num_ch_enc[-1], _HIDDEN, kernel_size=1)
        self.head = nn.Sequential(
            nn.Conv2d(_HIDDEN * num_input_features, _HIDDEN, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(_HIDDEN, _HIDDEN, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(_HIDDEN, 6 * num_frames_to_predict_for, kernel_size=1),
        )
        self.relu = nn.ReLU(inplace=False)

    @property
    def last_layer(self) -> nn.Conv2d:
        """The final 1x1 convolution (the one that produces the 6 k pose channels)."""
        return self.head[-1]

    def forward(self, features: Sequence[Tensor]) -> tuple[Tensor, Tensor]:
        """Motions from the deepest feature map of each encoder pass.

        Args:
            features: ``n`` tensors (B, num_ch_enc[-1], h, w).

        Returns:
            ``(axis_angle, translation)``, each (B, k, 3).
        """
        if len(features) != self.num_input_features:
            raise ValueError(f"PoseDecoder expects {self.num_input_features} feature maps, got {len(features)}")
        x = torch.cat([self.relu(self.squeeze(f)) for f in features], dim=1)
        out = POSE_SCALE * self.head(x).mean(dim=(2, 3))
        out = out.view(-1, self.num_frames_to_predict_for, 6)
        return out[..., :3], out[..., 3:]
