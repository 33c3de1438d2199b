"""Entropic optimal transport between point clouds: the Sinkhorn iteration of PLG-IN's Algorithm 1.

Pure functions, batched over a leading dimension B; device and dtype follow the inputs.

``sinkhorn_cost(x, y)`` returns the paper's ``W~^2(X, Y) = <P, C>``: ``C_ij = |x_i - y_j|^2``, uniform weights,
and ``P`` the plan after ``n_iters`` alternating scaling updates (``u`` first, then ``v``, from ``v = 1``),
without the entropy term. The defaults (``eps = 1e-3``, 100 iterations, backend "unrolled") are the paper's.
``sinkhorn_potentials`` returns the log-domain potentials of the iteration, ``sinkhorn_plan`` the dense plan.

The iteration (``_iterate``) runs in the log domain on the two log-sum-exp reductions of a backend:
"unrolled" and "envelope" hold the dense cost (``dense.py``; autograd through every iteration, or the envelope
gradient of the final plan), "online" streams it in blocks (``online.py``, skipping the negligible blocks with
``truncation.py``), "keops" hands the reductions to KeOps (``keops.py``). The value and the envelope moments
come from the plan with an exact column marginal (``core.py``). Options, all off by default: eps-scaling
(``anneal``), early stopping (``tol``), unbalanced transport (``tau``) and point masks (``x_mask``, ``y_mask``).

docs/wcl.md states the numerics, the backends and every option.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import Tensor
from torch.autograd.function import FunctionCtx, once_differentiable

from plgin_train.ot import truncation
from plgin_train.ot.core import Reductions
from plgin_train.ot.dense import DenseEnvelope, DenseReductions
from plgin_train.ot.keops import KeOpsReductions
from plgin_train.ot.online import OnlineReductions

#: Values of ``grad``: the gradient of the dense backends (``backend``, when given, selects any backend).
GRAD_MODES = ("unrolled", "envelope")
#: Values of ``backend``.
BACKENDS = ("unrolled", "envelope", "online", "keops")
#: Points (both clouds together) per group of items that the online backend's ``sinkhorn_cost`` solves at once.
GROUP_POINTS = 2**18
#: Iterations per window of the alternating loop whose device-side checks (``tol``'s marginal error, the online
#: backend's warm-start check) are read on the host together: one wait for the device per window instead of one
#: per half-iteration. Without such checks (the paper's fixed iteration count) the loop never waits.
CHECK_EVERY = 10


class SinkhornPotentials(NamedTuple):
    """The result of the iteration.

    Attributes:
        f: (B, m) ``log u`` (``-inf`` for masked points); the plan is ``P_ij = exp(f_i + g_j - C_ij / eps)``.
        g: (B, n) ``log v``.
        iterations: iterations run (``n_iters`` unless ``tol`` stopped earlier).
        error: (B,) the last marginal error measured (see ``tol``), or None when none was measured.
    """

    f: Tensor
    g: Tensor
    iterations: int
    error: Tensor | None


# ----------------------------------------------------------------------------------------------- checks


def resolve_backend(grad: str, backend: str | None, owner: str = "sinkhorn") -> str:
    """The backend to use: ``backend``, or when it is None the dense backend of gradient ``grad`` ("unrolled" /
    "envelope").

    Raises:
        ValueError: unknown names, or ``grad="envelope"`` together with ``backend="unrolled"``.
    """
    if grad not in GRAD_MODES:
        raise ValueError(f"{owner}: grad must be one of {', '.join(GRAD_MODES)}, got '{grad}'")
    if backend is None:
        return grad
    if backend not in BACKENDS:
        raise ValueError(f"{owner}: backend must be one of {', '.join(BACKENDS)}, got '{backend}'")
    if grad == "envelope" and backend == "unrolled":
        raise ValueError(f"{owner}: grad='envelope' contradicts backend='unrolled' (which back-propagates)")
    return backend


def check_options(
    eps: float,
    n_iters: int,
    anneal: bool,
    anneal_iters: int | None,
    tol: float | None,
    tau: float | None,
    tile: int | None,
    owner: str = "sinkhorn",
) -> None:
    """ValueErrors naming ``owner`` for out-of-range Sinkhorn options (shared with the WCL loss)."""
    if not eps > 0:
        raise ValueError(f"{owner}: eps must be positive, got {eps}")
    if n_iters < 1:
        raise ValueError(f"{owner}: n_iters must be at least 1, got {n_iters}")
    if anneal and n_iters < 2:
        raise ValueError(f"{owner}: anneal needs n_iters >= 2 (schedule + final update), got {n_iters}")
    if anneal_iters is not None and not (anneal and 1 <= anneal_iters <= n_iters - 1):
        raise ValueError(
            f"{owner}: anneal_iters needs anneal=True and 1 <= anneal_iters <= n_iters - 1 = {n_iters - 1}, "
            f"got {anneal_iters} (anneal={anneal})"
        )
    if tol is not None and not tol > 0:
        raise ValueError(f"{owner}: tol must be positive or None, got {tol}")
    if tau is not None and not tau > 0:
        raise ValueError(f"{owner}: tau must be positive or None (balanced), got {tau}")
    if tile is not None and tile < 1:
        raise ValueError(f"{owner}: tile must be a positive number of points, got {tile}")


def _check_inputs(x: Tensor, y: Tensor, x_mask: Tensor | None, y_mask: Tensor | None) -> None:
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
    for name, mask, points in (("x_mask", x_mask, x), ("y_mask", y_mask, y)):
        if mask is not None and (mask.dtype != torch.bool or tuple(mask.shape) != tuple(points.shape[:2])):
            raise ValueError(
                f"sinkhorn: {name} must be a bool tensor of shape {tuple(points.shape[:2])}, "
                f"got {mask.dtype} {tuple(mask.shape)}"
            )


def _log_weights(mask: Tensor | None, points: Tensor) -> tuple[Tensor, Tensor | None]:
    """(B, N) log of the uniform weights over the valid points (``-inf`` elsewhere) and the (B,) items that have
    none; such an item is solved unmasked so that nothing is NaN, and its value is zeroed by the caller."""
    batch, size = points.shape[:2]
    if mask is None:
        # A broadcast view: no (B, N) buffer (5 MB per side at B = 12, 53,248 points).
        return points.new_full((1, 1), -math.log(size)).expand(batch, size), None
    empty = ~mask.any(dim=1)
    mask = mask | empty.unsqueeze(1)
    count = mask.sum(dim=1, keepdim=True).to(points.dtype)
    log_w = torch.where(mask, -torch.log(count), torch.full_like(count, -math.inf))
    return log_w, empty


class _EnvelopeCost(torch.autograd.Function):
    """``<P, C>`` of the final plan with ``C`` differentiable (the envelope gradient).

    ``solve(need_y)`` runs the iteration and returns the value (B,), ``sum_j P_ij (x_i - y_j)`` (B, m, D) and,
    when ``need_y`` (``y`` needs a gradient), ``sum_i P_ij (y_j - x_i)`` (B, n, D); backward scales them
    (``dC_ij / dx_i = 2 (x_i - y_j)``). Only the moments are kept, not the reductions, so that whatever those
    hold (the truncated backend's clusters) is freed as soon as the value is known.
    """

    @staticmethod
    def forward(ctx: FunctionCtx, x: Tensor, y: Tensor, solve: Callable[[bool], tuple]) -> Tensor:
        value, x_moment, y_moment = solve(ctx.needs_input_grad[1])
        ctx.save_for_backward(x_moment, y_moment)
        return value

    @staticmethod
    @once_differentiable
    def backward(ctx: FunctionCtx, grad_value: Tensor) -> tuple[Tensor | None, Tensor | None, None]:
        x_moment, y_moment = ctx.saved_tensors
        scale = 2.0 * grad_value[:, None, None]
        # Unless the graph is kept for another backward, the moments are not needed again: scale them in place
        # into the gradients (two (B, N, D) tensors fewer at the peak). Without the engine's answer, copy.
        if _graph_is_kept():
            grad_x = scale * x_moment if ctx.needs_input_grad[0] else None
            grad_y = scale * y_moment if ctx.needs_input_grad[1] else None
        else:
            grad_x = x_moment.mul_(scale) if ctx.needs_input_grad[0] else None
            grad_y = y_moment.mul_(scale) if ctx.needs_input_grad[1] else None
        return grad_x, grad_y, None


def _graph_is_kept() -> bool:
    """Whether the running backward keeps the graph (``retain_graph``), so that saved tensors may be read again;
    True where this PyTorch does not tell."""
    keep_graph = getattr(torch._C._autograd, "_get_current_graph_task_keep_graph", None)
    return True if keep_graph is None else bool(keep_graph())


# --------------------------------------------------------------------------------------------- the loop


def _residual(log_w: Tensor, old: Tensor, new: Tensor) -> Tensor:
    """(B,) ``sum_i w_i |exp(old_i - new_i) - 1|``: for a balanced update ``new = log w - lse`` this is
    ``|P 1 - w|_1`` of the plan built with ``old``, since its row sums are ``exp(old_i + lse_i)``."""
    valid = torch.isfinite(log_w)
    terms = torch.exp(log_w) * torch.expm1(torch.where(valid, old - new, 0.0)).abs()
    return terms.sum(dim=1)


def _damping(tau: float | None, eps: float) -> float:
    """``kappa = tau / (tau + eps)``, the factor of an unbalanced update's log-sum-exp; 1 when balanced."""
    return 1.0 if tau is None else tau / (tau + eps)


def _iterate(
    reductions: Reductions,
    log_a: Tensor,
    log_b: Tensor,
    eps: float,
    n_iters: int,
    anneal: bool,
    anneal_iters: int | None,
    tol: float | None,
    tau: float | None,
    diameter2: Callable[[], float],
) -> SinkhornPotentials:
    """The Sinkhorn iteration on potentials ``phi = f - log a`` and ``psi = g - log b`` (finite even where a
    weight is 0, so that averaging and rescaling never meet ``inf - inf``); differentiable if the reductions are.

    A balanced update is ``f = log a - logsumexp_j(g_j - C_ij / eps)``; an unbalanced one multiplies the
    log-sum-exp by ``kappa = tau / (tau + eps)``.
    """

    def kappa(e: float) -> float:
        return _damping(tau, e)

    def row(psi: Tensor, e: float) -> Tensor:
        lse = reductions.row_lse(log_b + psi, 1.0 / e)
        return -lse if tau is None else -kappa(e) * lse

    def col(phi: Tensor, e: float) -> Tensor:
        lse = reductions.col_lse(log_a + phi, 1.0 / e)
        return -lse if tau is None else -kappa(e) * lse

    def window(phi: Tensor | None, psi: Tensor, count: int) -> list[tuple[Tensor, Tensor, Tensor | None]]:
        # ``count`` of Algorithm 1's iterations at the target eps (u, then v); per iteration the potentials and,
        # with ``tol``, the marginal error of the plan before its u update (None where there is no predecessor).
        states = []
        for _ in range(count):
            new_phi = row(psi, eps)
            error = None
            if tol is not None and phi is not None:
                with torch.no_grad():
                    error = _residual(log_a, phi, new_phi)
            phi = new_phi
            psi = col(phi, eps)
            states.append((phi, psi, error))
        return states

    def alternate(phi: Tensor | None, psi: Tensor, count: int) -> SinkhornPotentials:
        # Windows of CHECK_EVERY iterations; the device-side checks of a window (the early stop, the online
        # backend's warm-start check) are read together at its end, the window's one wait for the device.
        begin = getattr(reductions, "begin_window", None)
        done, error = 0, None
        while done < count:
            size = min(CHECK_EVERY, count - done)
            saved = begin() if begin is not None else None
            states = window(phi, psi, size)
            warm_ok = reductions.end_window() if begin is not None else None
            flags = [e.max() < tol for _, _, e in states if e is not None] if tol is not None else []
            if warm_ok is None and not flags:
                phi, psi, _ = states[-1]
                done += size
                continue
            host = torch.stack(flags + ([warm_ok] if warm_ok is not None else [])).tolist()
            if warm_ok is not None and not host.pop():
                # A warm-started log-sum-exp of the window was out of range: redo the window with exact maxima.
                reductions.redo_window(saved)
                states = window(phi, psi, size)
                flags = [e.max() < tol for _, _, e in states if e is not None] if tol is not None else []
                host = torch.stack(flags).tolist() if flags else []
            measured = [i for i, (_, _, e) in enumerate(states) if e is not None]
            stop = next((i for i, converged in zip(measured, host) if converged), None)
            if stop is not None:
                phi, psi, error = states[stop]
                return SinkhornPotentials(log_a + phi, log_b + psi, done + stop + 1, error)
            phi, psi, last_error = states[-1]
            error = last_error if last_error is not None else error
            done += size
        return SinkhornPotentials(log_a + phi, log_b + psi, done, error)

    if not anneal:
        # v = 1 initially: g = 0 on the valid points.
        return alternate(None, torch.where(torch.isfinite(log_b), -log_b, 0.0), n_iters)

    steps = n_iters - 1 if anneal_iters is None else anneal_iters
    start = max(diameter2(), eps)
    schedule = [start * (eps / start) ** (k / (steps - 1)) for k in range(steps - 1)] + [eps]
    # From zero potentials at the largest eps, both halves from the same (zero) potentials.
    phi = row(torch.zeros_like(log_b), schedule[0])
    psi = col(torch.zeros_like(log_a), schedule[0])
    for previous, e in zip(schedule, schedule[1:]):
        # The dual potentials in cost units, eps * phi, carry over to the next eps.
        phi, psi = phi * (previous / e), psi * (previous / e)
        new_phi, new_psi = row(psi, e), col(phi, e)
        phi, psi = 0.5 * (phi + new_phi), 0.5 * (psi + new_psi)
    # At the target eps alternating updates are safe again and converge twice as fast as averaged ones.
    result = alternate(phi, psi, n_iters - steps)
    return result._replace(iterations=steps + result.iterations)


def _squared_diameter(x: Tensor, y: Tensor) -> Callable[[], float]:
    """A callable for the largest squared bounding-box diagonal of a batch item's two clouds (an upper bound
    of every cost): lazy, because only annealing needs it and it waits for the device."""

    def compute() -> float:
        points = torch.cat([x.detach(), y.detach()], dim=1)
        extent = points.amax(dim=1) - points.amin(dim=1)
        return float(extent.square().sum(dim=1).max())

    return compute


def truncation_default(x: Tensor, y: Tensor) -> bool:
    """Whether ``truncate=None`` truncates: when both clouds have at least 4 clusters of the smallest size."""
    return min(x.shape[1], y.shape[1]) >= 4 * truncation.MIN_CLUSTER


def check_truncate(backend: str, truncate: bool | None, owner: str = "sinkhorn") -> None:
    """``truncate`` is an option of the online backend: a ValueError naming ``owner`` for any other."""
    if truncate and backend != "online":
        raise ValueError(f"{owner}: truncate applies to backend 'online' only, got backend '{backend}'")


def _reductions(
    backend: str, x: Tensor, y: Tensor, tile: int | None, fuse: bool | None, truncate: bool | None = None
) -> Reductions:
    if backend in ("unrolled", "envelope"):
        return DenseReductions(x, y)
    if backend == "online":
        online = OnlineReductions(x, y, tile, fuse)
        if truncate or (truncate is None and truncation_default(x, y)):
            return truncation.TruncatedReductions(x, y, online, online.fused)
        return online
    return KeOpsReductions(x, y)


def _validated_log_weights(
    x: Tensor, y: Tensor, x_mask: Tensor | None, y_mask: Tensor | None, options: tuple
) -> tuple[Tensor, Tensor | None, Tensor, Tensor | None]:
    """Check the options ``(eps, n_iters, anneal, anneal_iters, tol, tau, tile)`` and the inputs; return
    ``log_a, empty_x, log_b, empty_y`` (see ``_log_weights``)."""
    check_options(*options)
    _check_inputs(x, y, x_mask, y_mask)
    return (*_log_weights(x_mask, x), *_log_weights(y_mask, y))


def sinkhorn_potentials(
    x: Tensor,
    y: Tensor,
    eps: float = 1e-3,
    n_iters: int = 100,
    *,
    backend: str = "unrolled",
    anneal: bool = False,
    anneal_iters: int | None = None,
    tol: float | None = None,
    tau: float | None = None,
    x_mask: Tensor | None = None,
    y_mask: Tensor | None = None,
    tile: int | None = None,
    fuse: bool | None = None,
    truncate: bool | None = None,
) -> SinkhornPotentials:
    """The log-domain Sinkhorn iteration (Algorithm 1, lines 3-6, with the options of ``sinkhorn_cost``).

    Differentiable (unrolled) with backend "unrolled"; the other backends run under ``no_grad``.

    Args:
        x: (B, m, D) first cloud.
        y: (B, n, D) second cloud.
        eps: entropic regularisation ``eps > 0`` (squared distance units).
        n_iters: iterations, each one update of ``f`` and one of ``g``.
        backend: "unrolled", "envelope" (both dense), "online" or "keops".
        anneal, anneal_iters, tol, tau, x_mask, y_mask: see ``sinkhorn_cost``.
        tile: points per block of the online backend (default 4096 fused, 256 eager).
        fuse: online backend only: fuse blocks with ``torch.compile`` (None: where it works).
        truncate: online backend only: skip the negligible blocks (``plgin_train.ot.truncation``; None: when
            both clouds have at least 128 points).

    Returns:
        The potentials, the number of iterations and the last marginal error.
    """
    if backend not in BACKENDS:
        raise ValueError(f"sinkhorn: backend must be one of {', '.join(BACKENDS)}, got '{backend}'")
    check_truncate(backend, truncate)
    options = (eps, n_iters, anneal, anneal_iters, tol, tau, tile)
    log_a, _, log_b, _ = _validated_log_weights(x, y, x_mask, y_mask, options)
    with torch.set_grad_enabled(torch.is_grad_enabled() and backend == "unrolled"):
        reductions = _reductions(backend, x, y, tile, fuse, truncate)
        return _iterate(reductions, log_a, log_b, eps, n_iters, anneal, anneal_iters, tol, tau, _squared_diameter(x, y))


def sinkhorn_plan(
    x: Tensor,
    y: Tensor,
    eps: float = 1e-3,
    n_iters: int = 100,
    *,
    anneal: bool = False,
    anneal_iters: int | None = None,
    tol: float | None = None,
    tau: float | None = None,
    x_mask: Tensor | None = None,
    y_mask: Tensor | None = None,
) -> Tensor:
    """The Sinkhorn plan ``P = diag(u) G diag(v)`` of Algorithm 1 (dense, differentiable, unrolled).

    After the last ``v`` update of a balanced iteration the column sums are exactly ``1/n``; the row sums
    approach ``1/m`` as the iteration converges.

    Args:
        x: (B, m, D) first cloud.
        y: (B, n, D) second cloud.
        eps: entropic regularisation ``eps > 0`` (squared distance units).
        n_iters: number of iterations.
        anneal, anneal_iters, tol, tau, x_mask, y_mask: see ``sinkhorn_cost``.

    Returns:
        (B, m, n) the plan.
    """
    options = (eps, n_iters, anneal, anneal_iters, tol, tau, None)
    log_a, _, log_b, _ = _validated_log_weights(x, y, x_mask, y_mask, options)
    reductions = DenseReductions(x, y)
    result = _iterate(reductions, log_a, log_b, eps, n_iters, anneal, anneal_iters, tol, tau, _squared_diameter(x, y))
    return reductions.plan(result.f, log_b, _damping(tau, eps), 1.0 / eps)


def sinkhorn_cost(
    x: Tensor,
    y: Tensor,
    eps: float = 1e-3,
    n_iters: int = 100,
    grad: str = "unrolled",
    *,
    backend: str | None = None,
    anneal: bool = False,
    anneal_iters: int | None = None,
    tol: float | None = None,
    tau: float | None = None,
    x_mask: Tensor | None = None,
    y_mask: Tensor | None = None,
    tile: int | None = None,
    fuse: bool | None = None,
    truncate: bool | None = None,
) -> Tensor:
    """The paper's regularised Wasserstein distance ``W~^2(X, Y) = <P, C>`` (Algorithm 1).

    Args:
        x: (B, m, D) first cloud (D = 3 for point clouds), uniform weights ``1/m``.
        y: (B, n, D) second cloud, uniform weights ``1/n``; ``m != n`` is allowed.
        eps: entropic regularisation ``eps > 0`` in squared distance units (the paper: 1e-3 m^2).
        n_iters: number of iterations (the paper: 100).
        grad: the dense backend by its gradient, "unrolled" (the paper's) or "envelope"; ``backend`` wins.
        backend: "unrolled", "envelope", "online" or "keops" (docs/wcl.md); None: ``grad``.
        anneal: eps-scaling with symmetric averaged updates.
        anneal_iters: iterations of the eps schedule (default ``n_iters - 1``); the rest run at ``eps``.
        tol: stop once the marginal L1 error is below ``tol`` (checked in the alternating iterations).
        tau: unbalanced transport with KL-relaxed marginals of strength ``tau`` (m^2); None: balanced.
        x_mask: (B, m) bool, False drops the point.
        y_mask: (B, n) bool.
        tile: points per block of the online backend.
        fuse: online backend: fuse the blocks with ``torch.compile`` (None: where it works).
        truncate: online backend: skip the blocks of negligible terms, same result to rounding
            (``plgin_train.ot.truncation``; None: when both clouds have at least 128 points).

    Returns:
        (B,) ``sum_ij P_ij C_ij`` per batch item (0 for an item whose mask leaves no point on a side).
    """
    backend = resolve_backend(grad, backend)
    check_truncate(backend, truncate)
    options = (eps, n_iters, anneal, anneal_iters, tol, tau, tile)
    log_a, empty_x, log_b, empty_y = _validated_log_weights(x, y, x_mask, y_mask, options)
    diameter2 = _squared_diameter(x, y)
    if backend == "unrolled":
        reductions = DenseReductions(x, y)
        result = _iterate(reductions, log_a, log_b, eps, n_iters, anneal, anneal_iters, tol, tau, diameter2)
        plan = reductions.plan(result.f, log_b, _damping(tau, eps), 1.0 / eps)
        value = (plan * reductions.cost).sum(dim=(1, 2))
    else:
        # The online backend solves the (independent) items in groups, so that its working memory is that of a
        # group; the results go straight into batch-sized tensors.
        group = x.shape[0]
        if backend == "online":
            group = max(1, GROUP_POINTS // (x.shape[1] + y.shape[1]))

        def solve(need_y: bool) -> tuple[Tensor, Tensor, Tensor | None]:
            x_all, y_all = x.detach(), y.detach()
            value, x_moment = x_all.new_empty(x.shape[0]), torch.empty_like(x_all)
            y_moment = torch.empty_like(y_all) if need_y else None
            for start in range(0, x.shape[0], group):
                items = slice(start, start + group)
                x_part, y_part = x_all[items], y_all[items]
                reductions = _reductions(backend, x_part, y_part, tile, fuse, truncate)
                result = _iterate(
                    reductions, log_a[items], log_b[items], eps, n_iters, anneal, anneal_iters, tol, tau, diameter2
                )
                moments = DenseEnvelope(x_part, y_part) if backend == "envelope" else reductions
                del reductions
                value[items], x_moment[items], y_items = moments.moments(
                    result.f, log_b[items], _damping(tau, eps), 1.0 / eps, need_y
                )
                if need_y:
                    y_moment[items] = y_items
                del moments, result, y_items
            return value, x_moment, y_moment

        value = _EnvelopeCost.apply(x, y, solve)
    for empty in (empty_x, empty_y):
        if empty is not None:
            value = torch.where(empty, torch.zeros_like(value), value)
    return value
