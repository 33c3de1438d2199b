"""Gordon et al.'s randomised layer normalisation, their substitute for batch norm in the depth encoder.

Follows ``depth_from_video_in_the_wild/randomized_layer_normalization.py`` and its use in ``model.py``. Every
(sample, channel) plane is normalised with its own spatial mean and (biased) variance, then scaled and shifted
by per-channel ``weight`` (gamma, init 1) and ``bias`` (beta, init 0)::

    y = (x - m) / sqrt(v + 1e-3) * weight + bias

In training the statistics are multiplied by independent noise, ``m = mean * (1 + n1)`` and
``v = var * (1 + n2)``, with ``n1, n2`` drawn per sample and channel from a normal distribution of standard
deviation ``stddev`` truncated at two standard deviations (TensorFlow's ``truncated_normal``). Gordon et al.
ramp ``stddev`` parabolically, ``0.5 * min(step / 10000, 1)^2`` (``noise_stddev``), 0.5 being the largest value
for which the factor ``1 + n`` stays positive. In evaluation mode there is no noise. Unlike batch norm the
output of a sample does not depend on the other samples of the batch, and there are no running statistics.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

#: Variance stabiliser of the reference.
LAYER_NORM_EPS = 1e-3
#: Steps over which the noise standard deviation ramps up, and its final value.
NOISE_RAMPUP_STEPS = 10_000
NOISE_MAX_STDDEV = 0.5
#: The noise is truncated at this many standard deviations.
NOISE_TRUNCATION = 2.0


def noise_stddev(step: int, rampup_steps: int = NOISE_RAMPUP_STEPS, max_stddev: float = NOISE_MAX_STDDEV) -> float:
    """Noise standard deviation at optimiser step ``step`` (0 at the first): ``max * min(step / rampup, 1)^2``."""
    if rampup_steps <= 0:
        return max_stddev
    return max_stddev * min(step / rampup_steps, 1.0) ** 2


class RandomizedLayerNorm(nn.Module):
    """Per-sample, per-channel spatial normalisation with multiplicative noise on its statistics in training.

    Args:
        num_channels: channels C of the (B, C, H, W) input.
        eps: added to the variance.

    Attributes:
        stddev: standard deviation of the training noise; the owning network sets it before each forward
            (0 = no noise).
    """

    def __init__(self, num_channels: int, eps: float = LAYER_NORM_EPS) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_channels))
        self.bias = nn.Parameter(torch.zeros(num_channels))
        self.eps = eps
        self.stddev = 0.0

    def forward(self, x: Tensor) -> Tensor:
        """Normalise ``x`` (B, C, H, W); returns the same shape."""
        if x.dim() != 4 or x.shape[1] != self.weight.numel():
            raise ValueError(f"RandomizedLayerNorm expects (B, {self.weight.numel()}, H, W), got {tuple(x.shape)}")
        mean = x.mean(dim=(2, 3), keepdim=True)
        var = x.var(dim=(2, 3), keepdim=True, unbiased=False)
        if self.training and self.stddev > 0:
            mean = mean * (1 + self._noise(mean))
            var = var * (1 + self._noise(var))
        scale = self.weight.view(1, -1, 1, 1) * torch.rsqrt(var + self.eps)
        return (x - mean) * scale + self.bias.view(1, -1, 1, 1)

    def _noise(self, like: Tensor) -> Tensor:
        """Truncated normal noise of ``like``'s shape, from torch's global generator (seeded by the trainer)."""
        bound = NOISE_TRUNCATION * self.stddev
        return nn.init.trunc_normal_(torch.empty_like(like), 0.0, self.stddev, -bound, bound)

    def extra_repr(self) -> str:
        return f"{self.weight.numel()}, eps={self.eps}"


def replace_batch_norms(module: nn.Module) -> int:
    """Replace every ``nn.BatchNorm2d`` below ``module`` by a ``RandomizedLayerNorm`` of its width, in place.

    Returns:
        The number of layers replaced.
    """
    replaced = 0
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d):
            setattr(module, name, RandomizedLayerNorm(child.num_features))
            replaced += 1
        else:
            replaced += replace_batch_norms(child)
    return replaced


def set_noise_stddev(module: nn.Module, stddev: float) -> None:
    """Set the training-noise standard deviation of every ``RandomizedLayerNorm`` below ``module``."""
    for layer in module.modules():
        if isinstance(layer, RandomizedLayerNorm):
            layer.stddev = stddev
