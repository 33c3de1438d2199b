"""Primitives shared by every Sinkhorn backend: the cost in difference form, the ``exp`` floor, block slices and
the interfaces a backend implements (``Reductions`` for the iteration, ``Moments`` for the envelope value and
gradient).

Every backend forms the final plan from the side updated last (the columns, ``g``) so that its column marginal
is exact: ``P_ij = m_j softmax_i(f_i - C_ij / eps)``, with ``m_j`` the column masses (``column_log_masses``),
which is ``exp(f_i + g_j - C_ij / eps)`` in exact arithmetic. The softmax is normalised by the sum of the very
terms it weights, so every column's cost ``sum_i P_ij C_ij / m_j`` is a convex combination of its costs: the
value lies in ``[min C, max C]`` (times the total mass ``sum_j m_j``, 1 when balanced) up to rounding, however
large the potentials. Formed from ``exp(f_i + g_j - C_ij / eps)`` instead, the rounding of ``f_i + g_j`` (several
nats when ``|f|, |g| ~ 1e8`` in float32, e.g. clouds 300 m apart at ``eps = 1e-3``) scales the mass by
``e^k``.
"""

from __future__ import annotations

import math
from typing import Protocol

import torch
from torch import Tensor


def squared_distances(x: Tensor, y: Tensor) -> Tensor:
    """Pairwise squared euclidean distances in difference form (accurate in float32, unlike ``cdist``).

    Args:
        x: (B, m, D) points, D >= 1.
        y: (B, n, D) points.

    Returns:
        (B, m, n) ``C_ij = sum_k (x_ik - y_jk)^2``.
    """
    # One coordinate at a time: peak memory is one (B, m, n) temporary instead of (B, m, n, D).
    cost = (x[:, :, 0:1] - y[:, :, 0].unsqueeze(1)).square()
    for k in range(1, x.shape[-1]):
        cost = cost + (x[:, :, k : k + 1] - y[:, :, k].unsqueeze(1)).square()
    return cost


def exp_floor(dtype: torch.dtype) -> float:
    """``log(tiny) + 1``: exponents below it are raised to it before ``exp``. Such a term is below ``3e-38`` of
    the largest term of its log-sum-exp, so the sum does not change, and ``exp`` of an argument that underflows
    is much slower on the CPU (docs/wcl.md, Numerics)."""
    return math.log(torch.finfo(dtype).tiny) + 1.0


def block_slices(size: int, tile: int) -> list[slice]:
    """Consecutive slices of at most ``tile`` of ``range(size)``."""
    return [slice(start, min(start + tile, size)) for start in range(0, size, tile)]


class Reductions(Protocol):
    """The two log-sum-exps of a Sinkhorn half-iteration, however the (B, m, n) cost is held."""

    def row_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        """(B, m) ``logsumexp_j(h_j - C_ij inv_eps)`` for column potentials ``h`` (B, n)."""

    def col_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        """(B, n) ``logsumexp_i(h_i - C_ij inv_eps)`` for row potentials ``h`` (B, m)."""


class Moments(Protocol):
    """The plan reductions of the envelope value and gradient."""

    def moments(
        self, f: Tensor, log_b: Tensor, kappa: float, inv_eps: float, need_y: bool
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """``value`` (B,) ``= sum_ij P_ij C_ij``, (B, m, D) ``sum_j P_ij (x_i - y_j)`` and, for ``need_y``,
        (B, n, D) ``sum_i P_ij (y_j - x_i)`` of the plan of the module docstring (exact column marginal)."""


#: Exponents of the plan's column weights are capped here: a column's shift may be a log-sum-exp computed by
#: another kernel than the weights (rounding differs by a few ulp of the potentials), and ``e^60`` times up to
#: 10^7 terms stays far from float32's overflow.
WEIGHT_CAP = 60.0


def column_log_masses(log_b: Tensor, kappa: float, lse: Tensor) -> Tensor:
    """(B, n) log column masses ``log sum_i P_ij`` of the plan after a ``g`` update from row potentials ``f``.

    The update ``g_j = log b_j - kappa lse_j`` with ``lse_j = logsumexp_i(f_i - C_ij / eps)`` gives the columns
    the mass ``exp(g_j + lse_j) = b_j exp((1 - kappa) lse_j)``: exactly ``b_j`` when balanced (``kappa = 1``).
    Formed from ``lse`` directly rather than from ``g``: ``g`` and ``lse`` cancel, and in float32 with
    potentials of 1e8 each carries an absolute rounding error of several nats.

    Args:
        log_b: (B, n) log weights of the columns (``-inf`` for dropped points).
        kappa: the damping ``tau / (tau + eps)``, 1 when balanced.
        lse: (B, n) the columns' log-sum-exps.
    """
    return log_b if kappa == 1.0 else log_b + (1.0 - kappa) * lse
