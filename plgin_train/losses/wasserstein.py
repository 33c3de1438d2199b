"""The Sinkhorn engine's former home: it is ``plgin_train.ot`` now; these names stay importable from here.

Re-exports only: patch ``plgin_train.ot.*`` (not this module) to change the engine's behaviour.
"""

from plgin_train.ot.core import block_slices, exp_floor, squared_distances
from plgin_train.ot.keops import keops_available
from plgin_train.ot.online import block_kernels, streamed_logsumexp, streamed_moments, sums_in_range
from plgin_train.ot.sinkhorn import (
    BACKENDS,
    GRAD_MODES,
    GROUP_POINTS,
    SinkhornPotentials,
    check_options,
    check_truncate,
    resolve_backend,
    sinkhorn_cost,
    sinkhorn_plan,
    sinkhorn_potentials,
    truncation_default,
)

__all__ = [
    "BACKENDS",
    "GRAD_MODES",
    "GROUP_POINTS",
    "SinkhornPotentials",
    "block_kernels",
    "block_slices",
    "check_options",
    "check_truncate",
    "exp_floor",
    "keops_available",
    "resolve_backend",
    "sinkhorn_cost",
    "sinkhorn_plan",
    "sinkhorn_potentials",
    "squared_distances",
    "streamed_logsumexp",
    "streamed_moments",
    "sums_in_range",
    "truncation_default",
]
