"""Network registry and the contracts of depth and pose networks.

Depth network contract (``DepthNet``):
    ``forward(image)`` with ``image: (B, 3, H, W)`` in [0, 1] (normalisation happens inside the network)
    returns ``{s: disp (B, 1, H/2^s, W/2^s)}`` for every scale in ``self.scales``;
    ``disp_to_depth(disp)`` converts a disparity of any shape to depth by the network's rule.

Pose network contract (``PoseNet``):
    ``forward(frames, frame_ids)`` with ``frames: {f: (B, 3, H, W)}`` (colour-augmented images in [0, 1]
    for every frame id, 0 = target) returns ``{("T", 0, f): (B, 4, 4)}`` for every source ``f != 0``:
    the transform mapping target-camera points into source-camera ``f`` (see ``plgin_train.schema``).
    Networks with an explainability branch also return ``("exp_mask", f, s)`` when built with masks.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from plgin_train.registry import NETWORKS, ConfigError


class DepthNet(nn.Module, ABC):
    """Base class of registered depth networks (see the module docstring for the contract)."""

    scales: Sequence[int]

    @abstractmethod
    def disp_to_depth(self, disp: torch.Tensor) -> torch.Tensor:
        """Depth from disparity, elementwise."""


class PoseNet(nn.Module, ABC):
    """Base class of registered pose networks (see the module docstring for the contract)."""

    #: True when the network predicts explainability masks ("exp_mask", f, s).
    has_explainability: bool = False


def build_network(spec: dict[str, Any], where: str, **injected: Any) -> nn.Module:
    """Build a network from a config entry ``{name: ..., **params}``.

    Args:
        spec: the entry; ``name`` selects the registered class, the other keys are its keyword arguments.
        where: dotted config path for error messages (e.g. ``model.depth``).
        injected: framework-supplied keywords (``scales``, ``frame_ids``), passed only when accepted.
    """
    params = dict(spec)
    name = params.pop("name", None)
    if name is None:
        raise ConfigError(f"{where}: missing 'name' (registered networks: {', '.join(NETWORKS.names())})")
    return NETWORKS.build(name, params, where=where, **injected)
