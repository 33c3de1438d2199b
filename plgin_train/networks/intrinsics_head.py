"""Gordon et al.'s learned intrinsics: focal lengths and principal point from the pose network's bottleneck.

Follows ``add_intrinsics_head`` of ``depth_from_video_in_the_wild/motion_prediction_net.py``. From the bottleneck
``b`` (the spatial mean of the pose encoder's deepest features, (B, C)) of an image pair of size W x H:

* focal lengths ``(fx, fy) = softplus(A b + a) * (W, H)``: positive, and of the order of the image size;
* principal point ``(cx, cy) = (C b + 0.5) * (W, H)``: starts near the image centre (no bias, as there).

``A``, ``C`` are 1x1 convolutions on a 1x1 map, i.e. linear layers ``C -> 2``. They start at **zero** here, so
the first intrinsics are the formula's intended defaults, ``f = ln 2 * (W, H)`` and the image centre. The
reference keeps TensorFlow's Xavier-uniform default, which suits its small motion-network bottleneck; on the
ResNet pose encoder's bottleneck (512 channels of O(1) activations) Xavier weights put the initial principal
point far outside the image (measured, 128x416, five seeds: ``cx`` from -0.63 W to 2.13 W, ``fx`` from 0.13 W
to 1.03 W), where the first warps sample nothing but the border. The weights still get gradients from the
first step (the bottleneck is not zero). ``intrinsics_pyramid`` turns the (B, 3, 3) matrix of the
input resolution into the schema's (B, 4, 4) ``("K", s)`` / ``("inv_K", s)`` for every scale, dividing
``fx, fy, cx, cy`` by ``2^s`` (the reference's ``get_multi_scale_intrinsics`` rule, which is also the
``monodepth2`` intrinsics convention of the datasets).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

#: Offset added to the principal-point output so that it starts at the image centre.
PRINCIPAL_POINT_OFFSET = 0.5


class IntrinsicsHead(nn.Module):
    """Pinhole intrinsics of an image pair from its pose-encoder bottleneck (see the module docstring).

    Args:
        in_channels: channels C of the bottleneck.
    """

    def __init__(self, in_channels: int) -> None:
        super().__init__()
        self.focal = nn.Linear(in_channels, 2)
        self.offset = nn.Linear(in_channels, 2, bias=False)
        for parameter in (self.focal.weight, self.focal.bias, self.offset.weight):
            nn.init.zeros_(parameter)

    def forward(self, bottleneck: Tensor, height: int, width: int) -> Tensor:
        """Intrinsics of the W x H input.

        Args:
            bottleneck: (B, C) spatial mean of the deepest encoder features.
            height: input image height H in pixels.
            width: input image width W in pixels.

        Returns:
            (B, 3, 3) ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.
        """
        if bottleneck.dim() != 2:
            raise ValueError(f"IntrinsicsHead expects a (B, C) bottleneck, got {tuple(bottleneck.shape)}")
        size = torch.tensor([width, height], dtype=bottleneck.dtype, device=bottleneck.device)
        focal = F.softplus(self.focal(bottleneck)) * size
        centre = (self.offset(bottleneck) + PRINCIPAL_POINT_OFFSET) * size
        K = torch.zeros(bottleneck.shape[0], 3, 3, dtype=bottleneck.dtype, device=bottleneck.device)
        K[:, 0, 0], K[:, 1, 1] = focal[:, 0], focal[:, 1]
        K[:, 0, 2], K[:, 1, 2] = centre[:, 0], centre[:, 1]
        K[:, 2, 2] = 1.0
        return K


def intrinsics_pyramid(K: Tensor, scales: Sequence[int]) -> dict[tuple[str, int], Tensor]:
    """The schema's ``("K", s)`` and ``("inv_K", s)`` for every scale from the intrinsics of scale 0.

    Args:
        K: (B, 3, 3) ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` of the full-resolution image.
        scales: pyramid scales ``s``; scale ``s`` divides ``fx, fy, cx, cy`` by ``2^s``.

    Returns:
        ``{("K", s): (B, 4, 4), ("inv_K", s): (B, 4, 4)}``; the inverse is the closed form
        ``[[1/fx, 0, -cx/fx], [0, 1/fy, -cy/fy], [0, 0, 1]]`` in the same homogeneous layout.
    """
    if K.dim() != 3 or tuple(K.shape[1:]) != (3, 3):
        raise ValueError(f"intrinsics_pyramid: K must have shape (B, 3, 3), got {tuple(K.shape)}")
    fx, fy, cx, cy = K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2]
    outputs: dict[tuple[str, int], Tensor] = {}
    for s in scales:
        factor = 2.0**-s
        K_s = torch.eye(4, dtype=K.dtype, device=K.device).repeat(K.shape[0], 1, 1)
        inv_s = K_s.clone()
        K_s[:, 0, 0], K_s[:, 1, 1] = fx * factor, fy * factor
        K_s[:, 0, 2], K_s[:, 1, 2] = cx * factor, cy * factor
        inv_s[:, 0, 0], inv_s[:, 1, 1] = 1 / (fx * factor), 1 / (fy * factor)
        inv_s[:, 0, 2], inv_s[:, 1, 2] = -cx / fx, -cy / fy
        outputs[("K", s)] = K_s
        outputs[("inv_K", s)] = inv_s
    return outputs
