"""An example of a loss kept outside the package: an L1 penalty on the gradient of the target's log-depth.

The difference of log-depth between neighbouring pixels is their relative depth change, so the penalty is the
same for a scene and the scene scaled by any factor (the scale that monocular training leaves free); it favours
depth maps that are piecewise constant in relative terms. A config loads the module and adds the loss with::

    imports: [examples.losses.depth_prior]
    add_losses:
      - {name: log_depth_gradient, weight: 0.01}

(or, on the command line, ``imports=[examples.losses.depth_prior] "losses.2={name: log_depth_gradient}"``);
docs/extending.md explains each part and tests/losses/test_example_loss.py trains with it.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from plgin_train.losses import LOSSES, Loss
from plgin_train.losses.common import check_scales, fetch


def log_depth_gradient(depth: Tensor) -> Tensor:
    """``mean |dx log D| + mean |dy log D|`` of a (B, 1, H, W) positive depth map, with forward differences."""
    log_depth = depth.log()
    dx = log_depth[:, :, :, 1:] - log_depth[:, :, :, :-1]
    dy = log_depth[:, :, 1:, :] - log_depth[:, :, :-1, :]
    return dx.abs().mean() + dy.abs().mean()


@LOSSES.register("log_depth_gradient")
class LogDepthGradient(Loss):
    """``weight * mean_s log_depth_gradient(("depth", 0, s))`` over the chosen scales.

    It reads the target's depth, which the model always computes, so ``needs`` stays empty.

    Args:
        weight: multiplier of the term (the trainer applies none).
        scales: depth scales to penalise (each must be one of ``model.scales``); default the finest.
    """

    needs = frozenset()

    def __init__(self, *, weight: float = 0.01, scales: Sequence[int] = (0,)) -> None:
        super().__init__()
        self.weight = weight
        self.scales = check_scales(scales, "log_depth_gradient")

    def forward(self, batch: dict, outputs: dict) -> dict[str, Tensor]:
        """Returns ``{"log_depth_gradient": weighted scalar}``."""
        terms = [
            log_depth_gradient(fetch(outputs, ("depth", 0, s), "outputs", "log_depth_gradient")) for s in self.scales
        ]
        return {"log_depth_gradient": self.weight * torch.stack(terms).mean()}
