"""Entropic optimal transport between point clouds (PLG-IN's Algorithm 1 and its faster, converging variants).

``sinkhorn.py`` is the public API and the iteration; the backends hold the (B, m, n) cost in different ways:
``dense.py`` materialises it ("unrolled", "envelope"), ``online.py`` streams it in fused blocks ("online"),
``truncation.py`` skips the online backend's negligible blocks (``truncate``), ``keops.py`` hands the
reductions to KeOps ("keops"); ``core.py`` holds what they share. Nothing here depends on the losses: WCL
(``plgin_train.losses.wcl``) is one user.
"""

from plgin_train.ot.core import squared_distances
from plgin_train.ot.keops import keops_available
from plgin_train.ot.sinkhorn import (
    BACKENDS,
    GRAD_MODES,
    SinkhornPotentials,
    check_options,
    check_truncate,
    resolve_backend,
    sinkhorn_cost,
    sinkhorn_plan,
    sinkhorn_potentials,
)

__all__ = [
    "BACKENDS",
    "GRAD_MODES",
    "SinkhornPotentials",
    "check_options",
    "check_truncate",
    "keops_available",
    "resolve_backend",
    "sinkhorn_cost",
    "sinkhorn_plan",
    "sinkhorn_potentials",
    "squared_distances",
]
