"""Kernel truncation's former home: it is ``plgin_train.ot.truncation`` now; these names stay importable here.

Re-exports only: patch ``plgin_train.ot.truncation`` (not this module) to change the engine's behaviour.
"""

from plgin_train.ot.truncation import (
    BOUND_SLACK,
    MIN_CLUSTER,
    Clusters,
    TruncatedReductions,
    box_distances,
    default_cluster,
    kd_order,
)

__all__ = ["BOUND_SLACK", "MIN_CLUSTER", "Clusters", "TruncatedReductions", "box_distances", "default_cluster", "kd_order"]
