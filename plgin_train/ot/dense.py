"""The dense reductions (backends "unrolled" and "envelope"): the (B, m, n) cost is materialised."""

from __future__ import annotations

import torch
from torch import Tensor
from torch.autograd.function import FunctionCtx, once_differentiable

from plgin_train.ot.core import column_log_masses, exp_floor, squared_distances
from plgin_train.ot.online import softmax_moments


class _DenseLogSumExp(torch.autograd.Function):
    """``logsumexp(potential - inv_eps C)`` over ``dim`` of a materialised (B, m, n) cost.

    ``dim = 2``: ``lse_i = logsumexp_j(h_j - C_ij / eps)`` with ``potential = h`` (B, n);
    ``dim = 1``: ``lse_j = logsumexp_i(h_i - C_ij / eps)`` with ``potential = h`` (B, m).

    The gradient is autograd's, but the (B, m, n) argument is recomputed in backward instead of being stored:
    back-propagating through ``n_iters`` iterations then keeps only the potentials, O(B (m + n)) per
    half-iteration, rather than one (B, m, n) tensor each (6.6 GB at B = 12, 832 points, 100 iterations).
    With ``S`` the softmax along ``dim``: ``d lse / d potential = S`` (summed over the kept axis) and
    ``d lse / d C = -S / eps``. First derivatives only (double backward raises).
    """

    @staticmethod
    def forward(
        ctx: FunctionCtx, potential: Tensor, cost: Tensor, inv_eps: float, dim: int, workspace: Tensor
    ) -> Tensor:
        # In place in a (B, m, n) workspace reused by every half-iteration: a fresh (B, m, n) allocation per
        # half-iteration fragments the CPU heap (glibc), so that the resident set grows with the iterations;
        # torch.logsumexp would also make its own shifted copy.
        argument = torch.sub(potential.unsqueeze(3 - dim), cost, alpha=inv_eps, out=workspace)
        shift = argument.amax(dim=dim, keepdim=True)
        floor = exp_floor(cost.dtype)
        total = argument.sub_(shift).clamp_(min=floor).exp_().sum(dim=dim)
        lse = total.log() + shift.squeeze(dim)
        # The shift and the sum rather than lse: backward normalises the recomputed terms by their own sum, so
        # that its softmax sums to 1 even where lse is rounded by several nats (potentials of 1e8 in float32),
        # which would otherwise scale the gradient by e^k at every half-iteration it passes back through.
        ctx.save_for_backward(potential, cost, shift, total)
        ctx.inv_eps = inv_eps
        ctx.dim = dim
        return lse

    @staticmethod
    @once_differentiable
    def backward(ctx: FunctionCtx, grad_lse: Tensor) -> tuple[Tensor | None, Tensor | None, None, None, None]:
        potential, cost, shift, total = ctx.saved_tensors
        dim, inv_eps = ctx.dim, ctx.inv_eps
        # The forward's operations on the same inputs: the same terms, which sum to ``total``.
        weighted = torch.sub(potential.unsqueeze(3 - dim), cost, alpha=inv_eps).sub_(shift)
        weighted.clamp_(min=exp_floor(cost.dtype)).exp_().mul_((grad_lse / total).unsqueeze(dim))
        grad_potential = weighted.sum(dim=3 - dim) if ctx.needs_input_grad[0] else None
        grad_cost = weighted.mul_(-inv_eps) if ctx.needs_input_grad[1] else None
        return grad_potential, grad_cost, None, None, None


class DenseReductions:
    """The Sinkhorn reductions on a materialised (B, m, n) cost (backends "unrolled" and "envelope")."""

    def __init__(self, x: Tensor, y: Tensor) -> None:
        self.cost = squared_distances(x, y)
        self.workspace = torch.empty_like(self.cost, requires_grad=False)

    def row_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        """(B, m) ``logsumexp_j(h_j - C_ij inv_eps)`` for ``h`` (B, n)."""
        return _DenseLogSumExp.apply(h, self.cost, inv_eps, 2, self.workspace)

    def col_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        """(B, n) ``logsumexp_i(h_i - C_ij inv_eps)`` for ``h`` (B, m)."""
        return _DenseLogSumExp.apply(h, self.cost, inv_eps, 1, self.workspace)

    def plan(self, f: Tensor, log_b: Tensor, kappa: float, inv_eps: float) -> Tensor:
        """(B, m, n) ``m_j softmax_i(f_i - C_ij inv_eps)``, the plan after a ``g`` update from ``f`` with exact
        column masses ``m_j`` (``plgin_train.ot.core``), differentiable.

        Args:
            f: (B, m) row potentials.
            log_b: (B, n) log column weights.
            kappa: the update's damping (1 balanced).
            inv_eps: ``1 / eps``.
        """
        argument = torch.sub(f.unsqueeze(2), self.cost, alpha=inv_eps)
        log_m = column_log_masses(log_b, kappa, torch.logsumexp(argument, dim=1))
        return torch.softmax(argument, dim=1) * torch.exp(log_m).unsqueeze(1)


class DenseEnvelope:
    """``moments`` of the dense backend: the streamed code with a single block."""

    def __init__(self, x: Tensor, y: Tensor) -> None:
        self.xt = x.detach().transpose(1, 2)
        self.yt = y.detach().transpose(1, 2)

    def moments(
        self, f: Tensor, log_b: Tensor, kappa: float, inv_eps: float, need_y: bool
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        value, x_moment, y_moment = softmax_moments(self.xt, self.yt, f, log_b, kappa, inv_eps, None, None, need_y)
        return value, x_moment.transpose(1, 2), None if y_moment is None else y_moment.transpose(1, 2)
