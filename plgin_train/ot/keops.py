"""The KeOps reductions (backend "keops"): the reductions of the online backend as lazy-tensor formulas
(optional package ``pykeops``)."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from plgin_train.ot.core import WEIGHT_CAP, column_log_masses, exp_floor

#: What ``backend="keops"`` needs.
KEOPS_INSTALL = "pip install pykeops"


def _keops_lazy_tensor() -> type:
    try:
        from pykeops.torch import LazyTensor
    except ImportError as error:
        raise ImportError(
            f"sinkhorn: backend 'keops' needs the optional package pykeops ({KEOPS_INSTALL}, or "
            f"pip install 'plgin-train[keops]'); it compiles each formula with a C++ compiler on first use. "
            f"Use backend 'online' for the same result without it."
        ) from error
    return LazyTensor


def keops_available() -> bool:
    """Whether ``pykeops`` can be imported."""
    try:
        _keops_lazy_tensor()
    except ImportError:
        return False
    return True


class KeOpsReductions:
    """The Sinkhorn reductions as KeOps lazy-tensor reductions (backend "keops")."""

    def __init__(self, x: Tensor, y: Tensor) -> None:
        self.lazy = _keops_lazy_tensor()
        self.x = x.detach().contiguous()
        self.y = y.detach().contiguous()

    def _pair(self, a: Tensor, b: Tensor, inv_eps: float) -> tuple[Any, Any, Any]:
        """Lazy (B, p, 1, D) and (B, 1, q, D) points and the ``1 / eps`` parameter."""
        lazy = self.lazy
        a_i, b_j = lazy(a[:, :, None, :]), lazy(b[:, None, :, :])
        # A parameter rather than a constant: one compiled formula serves every eps of a schedule.
        inv = lazy(torch.full((1,), inv_eps, dtype=a.dtype, device=a.device))
        return a_i, b_j, inv

    def _lse(self, a: Tensor, b: Tensor, h: Tensor, inv_eps: float) -> Tensor:
        a_i, b_j, inv = self._pair(a, b, inv_eps)
        h_j = self.lazy(h[:, None, :, None])
        return (h_j - ((a_i - b_j) ** 2).sum(-1) * inv).logsumexp(dim=2).squeeze(-1)

    def row_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        return self._lse(self.x, self.y, h, inv_eps)

    def col_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        return self._lse(self.y, self.x, h, inv_eps)

    def moments(
        self, f: Tensor, log_b: Tensor, kappa: float, inv_eps: float, need_y: bool
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """The plan ``m_j softmax_i(f_i - C_ij / eps)`` (``plgin_train.ot.core``): the value and the columns'
        moment are KeOps' soft-max-weighted sums over ``i`` (normalised by the sums of their own terms); the
        rows' moment weights ``exp(f_i - C_ij / eps - lse_j)``, exponents clamped as in ``softmax_moments``."""
        x_i, y_j, inv = self._pair(self.x, self.y, inv_eps)
        difference = x_i - y_j
        cost = (difference**2).sum(-1)
        argument = self.lazy(f[:, :, None, None]) - cost * inv  # (B, m, n) lazily
        lse = argument.logsumexp(dim=1).squeeze(-1)  # (B, n)
        mass = torch.exp(column_log_masses(log_b, kappa, lse))
        value = (mass * argument.sumsoftmaxweight(cost, dim=1).squeeze(-1)).sum(dim=1)
        y_moment = mass.unsqueeze(2) * argument.sumsoftmaxweight(-difference, dim=1) if need_y else None
        floor = exp_floor(f.dtype)
        weight = (argument - self.lazy(lse[:, None, :, None])).clamp(floor, WEIGHT_CAP).exp()
        x_moment = (weight * self.lazy(mass[:, None, :, None]) * difference).sum(dim=2)
        return value, x_moment, y_moment
