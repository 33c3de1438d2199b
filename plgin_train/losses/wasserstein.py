"""Entropic optimal transport between point clouds: the Sinkhorn iteration of PLG-IN's Algorithm 1.

Pure functions, batched over a leading dimension B; device and dtype follow the inputs.

``sinkhorn_cost(x, y)`` returns the paper's ``W~^2(X, Y) = <P, C>``: ``C_ij = |x_i - y_j|^2``, uniform weights
``1/m`` and ``1/n``, and ``P = diag(u) G diag(v)`` with ``G = exp(-C / eps)`` after ``n_iters`` alternating
scaling updates (``v = 1`` initially; each iteration updates ``u`` first, then ``v``). The value is the
transport cost of the entropic plan, **without** the entropy term (as in the paper and POT's ``sinkhorn2``).

Numerics (see REFERENCE.md section 5):

* The iteration runs in the log domain on the scaled potentials ``f_i = log u_i`` and ``g_j = log v_j``
  (the paper's ``eps log u`` and ``eps log v`` divided by ``eps``): at ``eps = 1e-3`` on metre-scale clouds
  almost every entry of ``G`` underflows in float32, so the multiplicative form cannot be used.
* The cost is computed in difference form ``sum_k (x_ik - y_jk)^2``. The expanded form
  ``|x|^2 + |y|^2 - 2 x.y`` loses up to ~1e-3 m^2 to cancellation on 80 m coordinates in float32, more than
  ``eps``. Centring the clouds first is not done: in difference form the subtraction of two nearby floats is
  exact (Sterbenz), and the near pairs are the only ones that carry mass, so centring would only add the
  rounding of the centring itself.
* With ``eps = 1e-3`` and 100 iterations the iteration is far from converged on realistic clouds
  (REFERENCE.md section 5): the value and the unrolled gradient are the paper's, not those of exact OT.

Gradients (``grad``):

* ``"unrolled"`` (the paper's method, default): back-propagation through every iteration, exactly autograd's
  gradient of the unrolled loop. Each half-iteration is a custom autograd function that recomputes its
  ``(B, m, n)`` log-sum-exp argument in backward instead of storing it, so memory is a few ``(B, m, n)``
  tensors plus ``O(B (m + n))`` per iteration (plain autograd keeps one ``(B, m, n)`` tensor per
  half-iteration: 6.6 GB at B = 12, 832 points, 100 iterations); backward costs about as much as forward.
* ``"envelope"``: the iterations run under ``no_grad``; the value ``<P, C>`` is recomputed with the final plan
  detached and ``C`` differentiable, so ``dL/dx_i = 2 sum_j P_ij (x_i - y_j)`` and
  ``dL/dy_j = 2 sum_i P_ij (y_j - x_i)``. Memory is constant in ``n_iters``. At convergence this is, by the
  envelope theorem, the exact gradient of the *regularised* cost ``<P, C> - eps H(P)``; it differs from the
  exact gradient of ``<P, C>`` by ``eps`` times the gradient of the plan's entropy, which vanishes when the plan
  is nearly a permutation (well-separated points) and as ``eps -> 0``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor
from torch.autograd.function import FunctionCtx, once_differentiable

#: Gradient modes accepted by ``sinkhorn_cost``.
GRAD_MODES = ("unrolled", "envelope")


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


def _check_inputs(x: Tensor, y: Tensor, eps: float, n_iters: int) -> None:
    if x.dim() != 3 or y.dim() != 3:
        raise ValueError(
            f"sinkhorn: x and y must have shape (B, m, D) and (B, n, D), got {tuple(x.shape)} and {tuple(y.shape)}"
        )
    if x.shape[0] != y.shape[0] or x.shape[2] != y.shape[2]:
        raise ValueError(
            f"sinkhorn: x and y must share batch size and point dimension, got {tuple(x.shape)} and {tuple(y.shape)}"
        )
    if x.shape[1] == 0 or y.shape[1] == 0 or x.shape[2] == 0:
        raise ValueError(f"sinkhorn: point clouds must not be empty, got {tuple(x.shape)} and {tuple(y.shape)}")
    if not eps > 0:
        raise ValueError(f"sinkhorn: eps must be positive, got {eps}")
    if n_iters < 1:
        raise ValueError(f"sinkhorn: n_iters must be at least 1, got {n_iters}")


class _ScalingUpdate(torch.autograd.Function):
    """One half-iteration ``out = log_w - logsumexp(potential - C / eps)`` over ``dim`` (1 or 2).

    ``dim = 2``: ``f_i = log a - logsumexp_j(g_j - C_ij / eps)`` with ``potential = g`` (B, n);
    ``dim = 1``: ``g_j = log b - logsumexp_i(f_i - C_ij / eps)`` with ``potential = f`` (B, m).

    The gradient is autograd's, but the (B, m, n) argument of the log-sum-exp is recomputed in backward
    instead of being stored: back-propagating through ``n_iters`` iterations then keeps only the potentials,
    O(B (m + n)) per iteration, rather than one (B, m, n) tensor per half-iteration (6.6 GB at B = 12,
    832 points, 100 iterations).
    With ``P = exp(potential - C / eps - logsumexp)`` the softmax along ``dim``:
    ``d out / d potential = -P`` summed over the kept axis and ``d out / d (C / eps) = +P``. First derivatives
    only (double backward raises).
    """

    @staticmethod
    def forward(ctx: FunctionCtx, potential: Tensor, scaled_cost: Tensor, log_weight: float, dim: int) -> Tensor:
        # Log-sum-exp in place on the argument: one (B, m, n) allocation per half-iteration instead of two
        # (torch.logsumexp allocates its own shifted copy), which also keeps the CPU heap from fragmenting.
        argument = potential.unsqueeze(3 - dim) - scaled_cost
        shift = argument.amax(dim=dim, keepdim=True)
        lse = argument.sub_(shift).exp_().sum(dim=dim).log_() + shift.squeeze(dim)
        out = log_weight - lse
        ctx.save_for_backward(potential, scaled_cost, out)
        ctx.log_weight = log_weight
        ctx.dim = dim
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx: FunctionCtx, grad_out: Tensor) -> tuple[Tensor | None, Tensor | None, None, None]:
        potential, scaled_cost, out = ctx.saved_tensors
        dim = ctx.dim
        # logsumexp = log_weight - out, so the softmax is exp(argument - log_weight + out).
        weighted = potential.unsqueeze(3 - dim) - scaled_cost
        weighted.add_((out - ctx.log_weight).unsqueeze(dim)).exp_().mul_(grad_out.unsqueeze(dim))
        grad_potential = -weighted.sum(dim=3 - dim) if ctx.needs_input_grad[0] else None
        grad_cost = weighted if ctx.needs_input_grad[1] else None
        return grad_potential, grad_cost, None, None


def sinkhorn_potentials(scaled_cost: Tensor, n_iters: int) -> tuple[Tensor, Tensor]:
    """Log-domain Sinkhorn iteration (Algorithm 1, lines 3-6) on a cost already divided by ``eps``.

    Differentiable (unrolled) with respect to ``scaled_cost``; see ``_ScalingUpdate`` for the memory.

    Args:
        scaled_cost: (B, m, n) ``C / eps``.
        n_iters: number of iterations, each updating ``f`` then ``g``.

    Returns:
        f: (B, m) ``log u``.
        g: (B, n) ``log v``; the plan is ``P_ij = exp(f_i + g_j - C_ij / eps)``.
    """
    batch, m, n = scaled_cost.shape
    log_a = -math.log(m)
    log_b = -math.log(n)
    # v = 1 initially, i.e. g = log v = 0.
    g = scaled_cost.new_zeros(batch, n)
    f = scaled_cost.new_zeros(batch, m)
    for _ in range(n_iters):
        # u = (1/m) / (G v)  ->  log u_i = log(1/m) - logsumexp_j(log v_j - C_ij / eps)
        f = _ScalingUpdate.apply(g, scaled_cost, log_a, 2)
        # v = (1/n) / (G^T u)  ->  log v_j = log(1/n) - logsumexp_i(log u_i - C_ij / eps)
        g = _ScalingUpdate.apply(f, scaled_cost, log_b, 1)
    return f, g


def sinkhorn_plan(x: Tensor, y: Tensor, eps: float = 1e-3, n_iters: int = 100) -> Tensor:
    """The Sinkhorn plan ``P = diag(u) G diag(v)`` of Algorithm 1 (differentiable, unrolled).

    After the last ``v`` update the column sums are exactly ``1/n``; the row sums approach ``1/m`` as the
    iteration converges.

    Args:
        x: (B, m, D) first cloud.
        y: (B, n, D) second cloud.
        eps: entropic regularisation ``eps > 0`` (squared distance units).
        n_iters: number of iterations.

    Returns:
        (B, m, n) the plan.
    """
    _check_inputs(x, y, eps, n_iters)
    scaled_cost = squared_distances(x, y) / eps
    f, g = sinkhorn_potentials(scaled_cost, n_iters)
    return torch.exp(f.unsqueeze(2) + g.unsqueeze(1) - scaled_cost)


def sinkhorn_cost(x: Tensor, y: Tensor, eps: float = 1e-3, n_iters: int = 100, grad: str = "unrolled") -> Tensor:
    """The paper's regularised Wasserstein distance ``W~^2(X, Y) = <P, C>`` (Algorithm 1).

    Args:
        x: (B, m, D) first cloud (D = 3 for point clouds), uniform weights ``1/m``.
        y: (B, n, D) second cloud, uniform weights ``1/n``; ``m != n`` is allowed.
        eps: entropic regularisation ``eps > 0`` in squared distance units (the paper: 1e-3 m^2).
        n_iters: number of iterations (the paper: 100).
        grad: "unrolled" (back-propagate through the iterations, the paper's method) or "envelope" (final plan
            detached, constant memory); see the module docstring.

    Returns:
        (B,) ``sum_ij P_ij C_ij`` per batch item.
    """
    if grad not in GRAD_MODES:
        raise ValueError(f"sinkhorn_cost: grad must be one of {', '.join(GRAD_MODES)}, got '{grad}'")
    _check_inputs(x, y, eps, n_iters)
    if grad == "unrolled":
        cost = squared_distances(x, y)
        scaled_cost = cost / eps
        f, g = sinkhorn_potentials(scaled_cost, n_iters)
        plan = torch.exp(f.unsqueeze(2) + g.unsqueeze(1) - scaled_cost)
        return (plan * cost).sum(dim=(1, 2))
    with torch.no_grad():
        plan = sinkhorn_plan(x, y, eps, n_iters)
    return (plan * squared_distances(x, y)).sum(dim=(1, 2))
