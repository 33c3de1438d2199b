"""Losses: registered loss modules (see ``build.py`` for the contract).

Importing this package registers every loss:

* monodepth2: ``monodepth2_photometric`` (photometric.py), ``edge_aware_smoothness`` (smoothness.py);
* Zhou et al.: ``view_synthesis_l1``, ``explainability`` (zhou.py), ``second_order_smoothness`` (smoothness.py);
* vid2depth: ``vid2depth_photometric`` (vid2depth.py), ``icp`` (icp.py);
* Gordon et al.: ``gordon_photometric``, ``pose_cycle_consistency`` (gordon.py), ``depth_consistency``
  (depth_consistency.py);
* PLG-IN: ``wcl`` (wcl.py, on ``sinkhorn_cost`` of wasserstein.py).

Helpers that several loss modules use (``fetch``, argument checks, ``full_precision``, ``ssim_valid``, the
sparse pixel grid, ``reconstruct_pairs``) live in ``common.py``.
"""

from plgin_train.losses import (  # noqa: F401  (registration)
    depth_consistency,
    gordon,
    icp,
    photometric,
    smoothness,
    vid2depth,
    wcl,
    zhou,
)
from plgin_train.losses.build import LOSSES, Loss, build_loss

__all__ = ["LOSSES", "Loss", "build_loss"]
