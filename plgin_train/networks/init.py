"""Weight initialisation shared by the SfMLearner-family networks (DispNet, PoseExpNet)."""

from __future__ import annotations

from torch import nn


def xavier_init_(network: nn.Module) -> None:
    """Xavier-uniform weights and zero biases for every (transposed) 2-D convolution, in place.

    This is the SfMLearner PyTorch port's initialisation. Modules are visited in ``network.modules()``
    order, so the random draws (and hence the weights for a given torch seed) do not depend on the caller.

    Args:
        network: module whose ``nn.Conv2d`` and ``nn.ConvTranspose2d`` submodules (itself included) are
            re-initialised; other modules (batch norms, ...) keep their defaults.
    """
    for module in network.modules():
        if isinstance(module, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(module.weight)
            if module.bias is not None:
                nn.init.zeros_(module.bias)
