"""The KeOps reductions (backend "keops"): the reductions of the online backend as lazy-tensor formulas
(optional package ``pykeops``)."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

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
        inv = lazy(torch.tensor([inv_eps], dtype=a.dtype, device=a.device))
        return a_i, b_j, inv

    def _lse(self, a: Tensor, b: Tensor, h: Tensor, inv_eps: float) -> Tensor:
        a_i, b_j, inv = self._pair(a, b, inv_eps)
        h_j = self.lazy(h[:, None, :, None])
        return (h_j - ((a_i - b_j) ** 2).sum(-1) * inv).logsumexp(dim=2).squeeze(-1)

    def row_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        return self._lse(self.x, self.y, h, inv_eps)

    def col_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        return self._lse(self.y, self.x, h, inv_eps)

    def moments(self, rows_first: bool, f: Tensor, g: Tensor, inv_eps: float) -> tuple[Tensor, Tensor]:
        a, b, h_a, h_b = (self.x, self.y, f, g) if rows_first else (self.y, self.x, g, f)
        a_i, b_j, inv = self._pair(a, b, inv_eps)
        difference = a_i - b_j
        cost = (difference**2).sum(-1)
        plan = (self.lazy(h_a[:, :, None, None]) + self.lazy(h_b[:, None, :, None]) - cost * inv).exp()
        value = (plan * cost).sum(dim=2).squeeze(-1).sum(dim=1)
        return value, (plan * difference).sum(dim=2)
