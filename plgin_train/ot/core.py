"""Primitives shared by every Sinkhorn backend: the cost in difference form, the ``exp`` floor, block slices and
the interfaces a backend implements (``Reductions`` for the iteration, ``Moments`` for the envelope value and
gradient)."""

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
    """``log(tiny) + 1``: exponents below it are raised to it before ``exp`` (see ``plgin_train.ot.sinkhorn``)."""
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

    def moments(self, rows_first: bool, f: Tensor, g: Tensor, inv_eps: float) -> tuple[Tensor, Tensor]:
        """``value`` (B,) ``= sum_ij P_ij C_ij`` and, for ``rows_first``, (B, m, D) ``sum_j P_ij (x_i - y_j)``,
        else (B, n, D) ``sum_i P_ij (y_j - x_i)``, with ``P_ij = exp(f_i + g_j - C_ij inv_eps)``."""
