"""Losses: registered loss modules (see ``build.py`` for the contract).

Importing this package registers every loss: ``monodepth2_photometric`` (photometric.py),
``edge_aware_smoothness`` and ``second_order_smoothness`` (smoothness.py), ``view_synthesis_l1`` and
``explainability`` (zhou.py).
"""

from plgin_train.losses import photometric, smoothness, zhou  # noqa: F401  (registration)
from plgin_train.losses.build import LOSSES, Loss, build_loss

__all__ = ["LOSSES", "Loss", "build_loss"]
