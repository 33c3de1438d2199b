"""Losses: every module of this package is imported here, and its ``@LOSSES.register`` classes register.

A new loss needs nothing but its own file: put it in this folder and its registration runs on the first lookup
of ``LOSSES`` (a loss kept outside the package is loaded through the config's ``imports``, docs/extending.md).
``build.py`` states the contract a loss follows.

* monodepth2: ``monodepth2_photometric`` (photometric.py), ``edge_aware_smoothness`` (smoothness.py);
* Zhou et al.: ``view_synthesis_l1``, ``explainability`` (zhou.py), ``second_order_smoothness`` (smoothness.py);
* vid2depth: ``vid2depth_photometric`` (vid2depth.py), ``icp`` (icp.py);
* Gordon et al.: ``gordon_photometric``, ``gordon_smoothness``, ``pose_cycle_consistency`` (gordon.py),
  ``depth_consistency`` (depth_consistency.py);
* PLG-IN: ``wcl`` (wcl.py, on ``sinkhorn_cost`` of ``plgin_train.ot``).

Helpers that several loss modules use (``fetch``, argument checks, ``full_precision``, ``ssim_valid``, the
sparse pixel grid, ``reconstruct_pairs``) live in ``common.py``; it and ``build.py`` register nothing.
"""

from importlib import import_module as _import_module
from pkgutil import iter_modules as _iter_modules

from plgin_train.losses.build import LOSSES, Loss, build_loss

# Sorted, so that the order of registration does not depend on the file system's listing.
for _module in sorted(info.name for info in _iter_modules(__path__)):
    _import_module(f"{__name__}.{_module}")

__all__ = ["LOSSES", "Loss", "build_loss"]
