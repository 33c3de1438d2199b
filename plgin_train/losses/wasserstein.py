"""Entropic optimal transport between point clouds: the Sinkhorn iteration of PLG-IN's Algorithm 1.

Pure functions, batched over a leading dimension B; device and dtype follow the inputs.

``sinkhorn_cost(x, y)`` returns the paper's ``W~^2(X, Y) = <P, C>``: ``C_ij = |x_i - y_j|^2``, uniform weights
``1/m`` and ``1/n``, and ``P = diag(u) G diag(v)`` with ``G = exp(-C / eps)`` after ``n_iters`` alternating
scaling updates (``v = 1`` initially; each iteration updates ``u`` first, then ``v``). The value is the
transport cost of the entropic plan, **without** the entropy term (as in the paper and POT's ``sinkhorn2``).
The defaults (``eps = 1e-3``, 100 iterations, ``backend = "unrolled"``) are the paper's.

Numerics (see REFERENCE.md section 5):

* The iteration runs in the log domain on ``f_i = log u_i`` and ``g_j = log v_j`` (the paper's ``eps log u``
  and ``eps log v`` divided by ``eps``): at ``eps = 1e-3`` on metre-scale clouds almost every entry of ``G``
  underflows in float32, so the multiplicative form cannot be used. Each half-iteration is a log-sum-exp,
  e.g. ``f_i = log(1/m) - logsumexp_j(g_j - C_ij / eps)``.
* The cost is computed in difference form ``sum_k (x_ik - y_jk)^2``. The expanded form
  ``|x|^2 + |y|^2 - 2 x.y`` loses up to ~1e-3 m^2 to cancellation on 80 m coordinates in float32, more than
  ``eps``. In difference form the subtraction of two nearby floats is exact (Sterbenz), and the near pairs are
  the only ones that carry mass. The envelope gradients ``sum_j P_ij (x_i - y_j)`` are likewise reduced in
  difference form rather than as ``x_i sum_j P_ij - sum_j P_ij y_j``.
* Inside a log-sum-exp, terms more than ``log(tiny) + 1`` (about -86 in float32) below the row maximum are
  raised to that floor before ``exp``: they are below ``3e-38`` relative to the largest term, so the sum is
  unchanged at any precision, and CPU ``exp`` is ~10x slower on arguments that underflow — which at
  ``eps = 1e-3`` is 99.9 % of them.
* With ``eps = 1e-3`` and 100 iterations the iteration is far from converged on realistic clouds
  (REFERENCE.md section 5): the value and the unrolled gradient are the paper's, not those of exact OT.

Backends (``backend``; the legacy ``grad`` argument names the first two):

* ``"unrolled"`` (the paper's method, default): the ``(B, m, n)`` cost is materialised and autograd
  back-propagates through every iteration. Each half-iteration is a custom autograd function that recomputes
  its log-sum-exp argument in backward instead of storing it, so memory is a few ``(B, m, n)`` tensors plus
  ``O(B (m + n))`` per iteration; backward costs about twice the forward.
* ``"envelope"``: the same dense iteration under ``no_grad``; the gradient comes from the final plan with
  ``C`` differentiable, ``dL/dx_i = 2 sum_j P_ij (x_i - y_j)`` and ``dL/dy_j = 2 sum_i P_ij (y_j - x_i)``.
  Memory is constant in ``n_iters``. At convergence this is, by the envelope theorem, the exact gradient of the
  *regularised* cost ``<P, C> - eps H(P)``; it differs from the gradient of ``<P, C>`` by ``eps`` times the
  gradient of the plan's entropy, which vanishes when the plan is nearly a permutation and as ``eps -> 0``.
  Where the plan has not converged the unrolled and envelope gradients legitimately differ.
* ``"online"``: the envelope gradient without ever materialising the ``(B, m, n)`` cost: every reduction
  streams over blocks of ``tile`` points and recomputes the costs of a block from the coordinates, forward and
  backward (a custom autograd function whose backward recomputes the plan block by block). Memory is
  ``O(B (m + n))`` plus one block. The log-sum-exp of a block is fused into one loop by ``torch.compile``
  (``fuse``): C++ on CPU, Triton on GPU, no temporary; two passes (maximum, then the sum of exponentials), or
  one, shifted by the previous iteration's log-sum-exp of the same side where that is safe (it is checked).
  Without a working compiler it falls back to eager blocks (a warning says so), ~2-4x slower on CPU.
  ``truncate`` (on by default when both clouds have at least 128 points) skips the blocks of the cost whose
  terms are all negligible, by a bound that holds for any potentials (``plgin_train.losses.truncation``): same
  values and gradients to rounding, with a fraction of the work (a third of the blocks at 832 points, a few
  percent on dense clouds). ``sinkhorn_cost`` solves a large batch in groups of items of at most
  ``GROUP_POINTS`` points (the items are independent), so that the working memory is a group's.
* ``"keops"``: like ``"online"`` with the reductions done by KeOps' lazy tensors (``pip install pykeops``;
  it compiles each formula with a C++ compiler, or nvcc on GPU, on first use).

All backends run the same iteration, so at the same ``n_iters`` they return the same value up to rounding;
``envelope``, ``online`` and ``keops`` also return the same gradient.

Options, all off by default so that the paper's setting is reproduced exactly:

* ``anneal``: eps-scaling. The iteration starts from zero dual potentials at ``eps_0 =`` the squared diameter
  of the two clouds and decreases eps geometrically to ``eps`` over the first ``anneal_iters`` iterations
  (default ``n_iters - 1``). The potentials are kept in cost units (GeomLoss' ``F = eps (f - log a)``) across
  eps changes, and every annealed iteration updates ``f`` and ``g`` from the *same* previous potentials and
  averages each with its old value (symmetric updates): with alternating updates an annealed iteration
  diverges (REFERENCE.md section 5). The remaining iterations (at least one) are Algorithm 1's alternating
  updates at ``eps``, warm-started, which are safe there and converge twice as fast as averaged ones.
* ``tol``: stop early once the marginal error ``|P 1 - a|_1`` of the current plan is below ``tol`` for every
  batch item (of a group, for the online backend's ``sinkhorn_cost``; the column marginals are exact after a
  ``g`` update). It is measured for free from two successive log-sum-exps and checked at every alternating
  iteration (with annealing: after the schedule); the iteration that detects it is finished. For ``tau`` it
  measures the change of ``u`` instead.
* ``tau``: unbalanced transport: the marginal constraints are relaxed to ``tau KL(P 1 | a) + tau KL(P^T 1 | b)``
  (GeomLoss / Sejourne et al.: entropy ``eps KL(P | a b^T)``), so a point without a counterpart keeps most of
  its mass instead of being matched far away; every update is damped by ``tau / (tau + eps)``. ``tau -> inf``
  is the balanced problem. The value is still the transport cost ``<P, C>`` of the (now lighter) plan; the
  envelope gradient is that of the whole unbalanced objective, which charges the mass left unmatched.
* ``x_mask``, ``y_mask``: points with ``False`` get zero weight (the others share the mass uniformly), i.e.
  they are dropped; an item with no valid point on either side costs 0.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Callable, NamedTuple, Protocol

import torch
from torch import Tensor
from torch.autograd.function import FunctionCtx, once_differentiable

#: Values of the legacy ``grad`` argument.
GRAD_MODES = ("unrolled", "envelope")
#: Values of ``backend``.
BACKENDS = ("unrolled", "envelope", "online", "keops")
#: What ``backend="keops"`` needs.
KEOPS_INSTALL = "pip install pykeops"
#: Default points per block of the online backend: fused blocks never materialise, so they can be large;
#: an eager block materialises a few (B, tile, tile) temporaries, so it is kept within the CPU's L2 cache.
FUSED_TILE = 4096
EAGER_TILE = 256
#: A sum of exponentials shifted by a guess of its log (``streamed_logsumexp``) is kept when within these bounds:
#: ``e^60`` is far from float32's overflow (``e^88``) for up to 10^7 terms, and above ``e^-40`` the terms raised
#: to the ``exp`` floor (``e^-86`` each, at most 10^7 of them) change it by less than 1e-13 relative.
WARM_LOW = math.exp(-40.0)
WARM_HIGH = math.exp(60.0)
#: Points (both clouds together) per group of items that the online backend's ``sinkhorn_cost`` solves at once.
GROUP_POINTS = 2**18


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
    """``log(tiny) + 1``: exponents below it are raised to it before ``exp`` (see the module docstring)."""
    return math.log(torch.finfo(dtype).tiny) + 1.0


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


# ----------------------------------------------------------------------------------------------- checks


def resolve_backend(grad: str, backend: str | None, owner: str = "sinkhorn") -> str:
    """The backend to use: ``backend``, or the legacy ``grad`` ("unrolled" / "envelope") when it is None.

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


# ------------------------------------------------------------------------------------ dense reductions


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
        # half-iteration fragments the CPU heap (glibc), which grew the resident set by ~1.5 GB over 100
        # iterations at B = 4, 832 points; torch.logsumexp would also make its own shifted copy.
        argument = torch.sub(potential.unsqueeze(3 - dim), cost, alpha=inv_eps, out=workspace)
        shift = argument.amax(dim=dim, keepdim=True)
        floor = exp_floor(cost.dtype)
        lse = argument.sub_(shift).clamp_(min=floor).exp_().sum(dim=dim).log_() + shift.squeeze(dim)
        ctx.save_for_backward(potential, cost, lse)
        ctx.inv_eps = inv_eps
        ctx.dim = dim
        return lse

    @staticmethod
    @once_differentiable
    def backward(ctx: FunctionCtx, grad_lse: Tensor) -> tuple[Tensor | None, Tensor | None, None, None, None]:
        potential, cost, lse = ctx.saved_tensors
        dim, inv_eps = ctx.dim, ctx.inv_eps
        weighted = torch.sub(potential.unsqueeze(3 - dim), cost, alpha=inv_eps).sub_(lse.unsqueeze(dim))
        weighted.clamp_(min=exp_floor(cost.dtype)).exp_().mul_(grad_lse.unsqueeze(dim))
        grad_potential = weighted.sum(dim=3 - dim) if ctx.needs_input_grad[0] else None
        grad_cost = weighted.mul_(-inv_eps) if ctx.needs_input_grad[1] else None
        return grad_potential, grad_cost, None, None, None


class _DenseReductions:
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

    def plan(self, f: Tensor, g: Tensor, inv_eps: float) -> Tensor:
        """(B, m, n) ``exp(f_i + g_j - C_ij inv_eps)``, differentiable."""
        return torch.exp(torch.sub(f.unsqueeze(2) + g.unsqueeze(1), self.cost, alpha=inv_eps))


# ---------------------------------------------------------------------------------- streamed reductions


def _block_cost(xt: Tensor, yt: Tensor) -> Tensor:
    """(B, p, q) squared distances in difference form between (B, D, p) and (B, D, q) coordinate blocks."""
    cost = (xt[:, 0, :, None] - yt[:, 0, None, :]).square_()
    for k in range(1, xt.shape[1]):
        cost.add_((xt[:, k, :, None] - yt[:, k, None, :]).square_())
    return cost


def _block_max(xt: Tensor, yt: Tensor, h: Tensor, inv_eps: Tensor) -> Tensor:
    """(B, p) ``max_j(h_j - C_ij inv_eps)`` over one block; ``inv_eps`` is a 0-d tensor so that a compiled
    kernel serves every eps of an annealing schedule."""
    return _block_cost(xt, yt).mul_(-inv_eps).add_(h.unsqueeze(1)).amax(dim=2)


def _block_sumexp(xt: Tensor, yt: Tensor, h: Tensor, shift: Tensor, inv_eps: Tensor, floor: float) -> Tensor:
    """(B, p) ``sum_j exp(max(h_j - C_ij inv_eps - shift_i, floor))`` over one block.

    A single reduction of a pointwise expression, so ``torch.compile`` fuses it into one loop that keeps
    nothing but the (B, p) sums."""
    argument = _block_cost(xt, yt).mul_(-inv_eps).add_(h.unsqueeze(1)).sub_(shift.unsqueeze(2))
    return argument.clamp_(min=floor).exp_().sum(dim=2)


_COMPILED: dict[str, Callable[..., Tensor]] = {}
_FUSION_WORKS: dict[tuple[str, torch.dtype], bool] = {}


def _compiled(name: str) -> Callable[..., Tensor]:
    if name not in _COMPILED:
        function = {"max": _block_max, "sumexp": _block_sumexp}[name]
        # dynamic: one kernel for every batch size, cloud size and block size.
        _COMPILED[name] = torch.compile(function, dynamic=True)
    return _COMPILED[name]


def fusion_available(device: torch.device, dtype: torch.dtype) -> bool:
    """Whether ``torch.compile`` builds the fused block kernels here (probed once per device type and dtype).

    A failure (no C++ compiler on CPU, no Triton on GPU, an unsupported device) warns once; the online backend
    then runs eager blocks.
    """
    key = (device.type, dtype)
    if key not in _FUSION_WORKS:
        inv_eps = torch.ones((), device=device, dtype=dtype)
        try:
            # Different sizes for every dimension, so that the compiled kernels do not assume any two are equal;
            # then a batch of 1, which torch.compile specialises (the truncated backend meets it, and compiling
            # it here keeps the ~50 MB and ~1 s of a compilation out of the measured iteration).
            for batch in (2, 1):
                xt = torch.zeros(batch, 3, 5, device=device, dtype=dtype)
                yt = torch.zeros(batch, 3, 7, device=device, dtype=dtype)
                h = torch.zeros(batch, 7, device=device, dtype=dtype)
                shift = _compiled("max")(xt, yt, h, inv_eps)
                _compiled("sumexp")(xt, yt, h, shift, inv_eps, exp_floor(dtype))
            _FUSION_WORKS[key] = True
        except Exception as error:  # any compiler failure means: use the eager blocks
            warnings.warn(
                f"sinkhorn: torch.compile cannot fuse the online log-sum-exp on {device.type} / {dtype} "
                f"({type(error).__name__}: {error}); using eager blocks, which are ~2-4x slower on CPU",
                RuntimeWarning,
                stacklevel=2,
            )
            _FUSION_WORKS[key] = False
    return _FUSION_WORKS[key]


def block_kernels(fused: bool) -> tuple[Callable[..., Tensor], Callable[..., Tensor]]:
    """The block maximum and block sum-of-exponentials kernels, compiled (``fused``) or eager.

    ``block_max(xt, yt, h, inv_eps)`` -> (B, p) ``max_j(h_j - C_ij inv_eps)`` and
    ``block_sumexp(xt, yt, h, shift, inv_eps, floor)`` -> (B, p) ``sum_j exp(max(h_j - C_ij inv_eps - shift_i,
    floor))``, for (B, D, p) and (B, D, q) contiguous coordinates, (B, q) potentials, a (B, p) shift and a 0-d
    ``inv_eps`` tensor.
    """
    if fused:
        return _compiled("max"), _compiled("sumexp")
    return _block_max, _block_sumexp


def block_slices(size: int, tile: int) -> list[slice]:
    """Consecutive slices of at most ``tile`` of ``range(size)``."""
    return [slice(start, min(start + tile, size)) for start in range(0, size, tile)]


def sums_in_range(total: Tensor) -> Tensor:
    """Which sums of exponentials shifted by a guess can be kept (``WARM_LOW < total < WARM_HIGH``, elementwise)."""
    return (total > WARM_LOW) & (total < WARM_HIGH)


def streamed_logsumexp(
    xt: Tensor, yt: Tensor, h: Tensor, inv_eps: float, tile: int, fused: bool, guess: Tensor | None = None
) -> Tensor:
    """``logsumexp_j(h_j - |x_i - y_j|^2 inv_eps)`` without materialising the (B, m, n) argument.

    Two passes over blocks of ``tile`` columns (and, eager, ``tile`` rows): the exact row maximum, then the sum
    of shifted exponentials. Fused blocks keep only (B, m) partial results; an eager block materialises a few
    (B, tile, tile) temporaries. With a ``guess`` of the result (Sinkhorn's previous log-sum-exp of the same
    side, which an iteration changes little) the sums are shifted by it instead, one pass; a row block where it
    is too far off (a sum outside ``[WARM_LOW, WARM_HIGH]``: it could have overflowed, or every term fell to
    the ``exp`` floor) is redone with the exact maximum.

    Args:
        xt: (B, D, m) coordinates of the points reduced for (transposed, contiguous).
        yt: (B, D, n) coordinates of the points reduced over.
        h: (B, n) potentials (``-inf`` for masked points, not all of them).
        inv_eps: ``1 / eps``.
        tile: points per block.
        fused: use the ``torch.compile`` kernels (see ``fusion_available``).
        guess: (B, m) finite shifts, or None.

    Returns:
        (B, m) the log-sum-exps.
    """
    block_max, block_sumexp = block_kernels(fused)
    inv = torch.tensor(inv_eps, dtype=xt.dtype, device=xt.device)
    floor = exp_floor(xt.dtype)
    columns = block_slices(yt.shape[2], tile)
    # Fused: every row at once and contiguous column blocks (copies of O(B n) values), so that the compiled
    # kernels always see the same layout; a strided view would recompile them (dynamo guards on strides).
    row_slices = [slice(None)] if fused else block_slices(xt.shape[2], tile)
    y_blocks = [yt[:, :, cols].contiguous() if fused else yt[:, :, cols] for cols in columns]
    h_blocks = [h[:, cols].contiguous() if fused else h[:, cols] for cols in columns]

    def sums(x_block: Tensor, shift: Tensor) -> Tensor:
        total = block_sumexp(x_block, y_blocks[0], h_blocks[0], shift, inv, floor)
        for y_block, h_block in zip(y_blocks[1:], h_blocks[1:]):
            total = total + block_sumexp(x_block, y_block, h_block, shift, inv, floor)
        return total

    results = []
    for rows in row_slices:
        x_block = xt[:, :, rows]
        if guess is not None:
            shift = guess[:, rows].contiguous()
            total = sums(x_block, shift)
            if bool(sums_in_range(total).all()):
                results.append(total.log_().add_(shift))
                continue
        shift = block_max(x_block, y_blocks[0], h_blocks[0], inv)
        for y_block, h_block in zip(y_blocks[1:], h_blocks[1:]):
            shift = torch.maximum(shift, block_max(x_block, y_block, h_block, inv))
        results.append(sums(x_block, shift).log_().add_(shift))
    return results[0] if len(results) == 1 else torch.cat(results, dim=1)


@torch.no_grad()
def streamed_moments(
    xt: Tensor, yt: Tensor, f: Tensor, g: Tensor, inv_eps: float, tile: int | None
) -> tuple[Tensor, Tensor]:
    """Row moments of the plan ``P_ij = exp(f_i + g_j - C_ij inv_eps)``, block by block (not differentiable:
    ``_EnvelopeCost`` turns them into the envelope gradient).

    Args:
        xt: (B, D, m) coordinates of the rows' points.
        yt: (B, D, n) coordinates of the columns' points.
        f: (B, m) row potentials.
        g: (B, n) column potentials.
        inv_eps: ``1 / eps``.
        tile: points per block along each axis; None: one block (three (B, m, n) buffers).

    Returns:
        value: (B,) ``sum_ij P_ij C_ij``.
        moment: (B, D, m) ``sum_j P_ij (x_i - y_j)`` (difference form: no cancellation on far coordinates).
    """
    batch, dims, m = xt.shape
    n = yt.shape[2]
    floor = exp_floor(xt.dtype)
    value = xt.new_zeros(batch)
    moment = xt.new_zeros(batch, dims, m)
    row_tile, col_tile = min(tile or m, m), min(tile or n, n)
    # Three block buffers reused by every block: fresh block-sized temporaries fragment the CPU heap, which
    # grew the resident set by tens of MB over the ~10^4 blocks of a 13,312-point cloud.
    work = xt.new_empty(3, batch, row_tile, col_tile)
    for rows in block_slices(m, row_tile):
        for cols in block_slices(n, col_tile):
            x_block, y_block = xt[:, :, rows], yt[:, :, cols]
            p, q = x_block.shape[2], y_block.shape[2]
            cost, plan, scratch = work[0, :, :p, :q], work[1, :, :p, :q], work[2, :, :p, :q]
            torch.sub(x_block[:, 0, :, None], y_block[:, 0, None, :], out=cost).square_()
            for k in range(1, dims):
                cost.add_(torch.sub(x_block[:, k, :, None], y_block[:, k, None, :], out=scratch).square_())
            torch.add(f[:, rows, None], g[:, None, cols], out=plan).add_(cost, alpha=-inv_eps)
            plan.clamp_(min=floor).exp_()
            value += torch.mul(plan, cost, out=scratch).sum(dim=(1, 2))
            for k in range(dims):
                difference = torch.sub(x_block[:, k, :, None], y_block[:, k, None, :], out=scratch)
                moment[:, k, rows] += difference.mul_(plan).sum(dim=2)
    return value, moment


class _OnlineReductions:
    """The Sinkhorn reductions streamed over blocks of the cost (backend "online")."""

    def __init__(self, x: Tensor, y: Tensor, tile: int | None, fuse: bool | None) -> None:
        self._points = (x.detach(), y.detach())
        self._transposed: tuple[Tensor, Tensor] | None = None
        #: The last log-sum-exp of each side ("row", "col") and its ``inv_eps``: the next one's shift.
        self.last: dict[str, tuple[Tensor, float]] = {}
        self.fused = fusion_available(x.device, x.dtype) if fuse is None else fuse
        self.tile = tile or (FUSED_TILE if self.fused else EAGER_TILE)

    @property
    def xt(self) -> Tensor:
        """(B, D, m) contiguous coordinates, made on first use (the truncated backend may never need them)."""
        return self._coordinates()[0]

    @property
    def yt(self) -> Tensor:
        """(B, D, n) likewise."""
        return self._coordinates()[1]

    def _coordinates(self) -> tuple[Tensor, Tensor]:
        if self._transposed is None:
            self._transposed = tuple(p.transpose(1, 2).contiguous() for p in self._points)
        return self._transposed

    def _lse(self, side: str, rows: Tensor, cols: Tensor, h: Tensor, inv_eps: float) -> Tensor:
        # The previous log-sum-exp of this side as the shift, at the same eps only (annealing changes it).
        previous = self.last.get(side)
        guess = previous[0] if previous is not None and previous[1] == inv_eps else None
        lse = streamed_logsumexp(rows, cols, h, inv_eps, self.tile, self.fused, guess)
        self.last[side] = (lse, inv_eps)
        return lse

    def row_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        return self._lse("row", self.xt, self.yt, h, inv_eps)

    def col_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        return self._lse("col", self.yt, self.xt, h, inv_eps)

    def moments(self, rows_first: bool, f: Tensor, g: Tensor, inv_eps: float) -> tuple[Tensor, Tensor]:
        """``streamed_moments`` of the rows (``rows_first``) or of the columns (then ``P`` is transposed)."""
        self.last.clear()  # the iteration is over
        tile = min(self.tile, EAGER_TILE)
        if rows_first:
            value, moment = streamed_moments(self.xt, self.yt, f, g, inv_eps, tile)
        else:
            value, moment = streamed_moments(self.yt, self.xt, g, f, inv_eps, tile)
        return value, moment.transpose(1, 2)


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


class _KeOpsReductions:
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


class _DenseEnvelope:
    """``moments`` of the dense backend: the streamed code with a single block."""

    def __init__(self, x: Tensor, y: Tensor) -> None:
        self.xt = x.detach().transpose(1, 2)
        self.yt = y.detach().transpose(1, 2)

    def moments(self, rows_first: bool, f: Tensor, g: Tensor, inv_eps: float) -> tuple[Tensor, Tensor]:
        if rows_first:
            value, moment = streamed_moments(self.xt, self.yt, f, g, inv_eps, None)
        else:
            value, moment = streamed_moments(self.yt, self.xt, g, f, inv_eps, None)
        return value, moment.transpose(1, 2)


# --------------------------------------------------------------------------------------------- the loop


def _residual(log_w: Tensor, old: Tensor, new: Tensor) -> Tensor:
    """(B,) ``sum_i w_i |exp(old_i - new_i) - 1|``: for a balanced update ``new = log w - lse`` this is
    ``|P 1 - w|_1`` of the plan built with ``old``, since its row sums are ``exp(old_i + lse_i)``."""
    valid = torch.isfinite(log_w)
    terms = torch.exp(log_w) * torch.expm1(torch.where(valid, old - new, 0.0)).abs()
    return terms.sum(dim=1)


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
        return 1.0 if tau is None else tau / (tau + e)

    def row(psi: Tensor, e: float) -> Tensor:
        lse = reductions.row_lse(log_b + psi, 1.0 / e)
        return -lse if tau is None else -kappa(e) * lse

    def col(phi: Tensor, e: float) -> Tensor:
        lse = reductions.col_lse(log_a + phi, 1.0 / e)
        return -lse if tau is None else -kappa(e) * lse

    def alternate(phi: Tensor | None, psi: Tensor, count: int) -> SinkhornPotentials:
        # Algorithm 1's loop at the target eps: u, then v, every iteration.
        error = None
        for iteration in range(1, count + 1):
            new_phi = row(psi, eps)
            converged = False
            if tol is not None and phi is not None:
                with torch.no_grad():
                    error = _residual(log_a, phi, new_phi)
                converged = bool(error.max() < tol)
            phi = new_phi
            psi = col(phi, eps)
            if converged:
                break
        return SinkhornPotentials(log_a + phi, log_b + psi, iteration, error)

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
    from plgin_train.losses.truncation import MIN_CLUSTER

    return min(x.shape[1], y.shape[1]) >= 4 * MIN_CLUSTER


def check_truncate(backend: str, truncate: bool | None, owner: str = "sinkhorn") -> None:
    """``truncate`` is an option of the online backend: a ValueError naming ``owner`` for any other."""
    if truncate and backend != "online":
        raise ValueError(f"{owner}: truncate applies to backend 'online' only, got backend '{backend}'")


def _reductions(
    backend: str, x: Tensor, y: Tensor, tile: int | None, fuse: bool | None, truncate: bool | None = None
) -> Reductions:
    if backend in ("unrolled", "envelope"):
        return _DenseReductions(x, y)
    if backend == "online":
        online = _OnlineReductions(x, y, tile, fuse)
        if truncate or (truncate is None and truncation_default(x, y)):
            # Imported here: the truncation module builds on this one's kernels.
            from plgin_train.losses.truncation import TruncatedReductions

            return TruncatedReductions(x, y, online, online.fused)
        return online
    return _KeOpsReductions(x, y)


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
    """The log-domain Sinkhorn iteration (Algorithm 1, lines 3-6, and the options of the module docstring).

    Differentiable (unrolled) with backend "unrolled"; the other backends run under ``no_grad``.

    Args:
        x: (B, m, D) first cloud.
        y: (B, n, D) second cloud.
        eps: entropic regularisation ``eps > 0`` (squared distance units).
        n_iters: iterations, each one update of ``f`` and one of ``g``.
        backend: "unrolled", "envelope" (both dense), "online" or "keops".
        anneal, anneal_iters, tol, tau, x_mask, y_mask: see the module docstring.
        tile: points per block of the online backend (default 4096 fused, 256 eager).
        fuse: online backend only: fuse blocks with ``torch.compile`` (None: where it works).
        truncate: online backend only: skip the negligible blocks (``plgin_train.losses.truncation``; None: when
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
        return _iterate(
            reductions, log_a, log_b, eps, n_iters, anneal, anneal_iters, tol, tau, _squared_diameter(x, y)
        )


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
        anneal, anneal_iters, tol, tau, x_mask, y_mask: see the module docstring.

    Returns:
        (B, m, n) the plan.
    """
    options = (eps, n_iters, anneal, anneal_iters, tol, tau, None)
    log_a, _, log_b, _ = _validated_log_weights(x, y, x_mask, y_mask, options)
    reductions = _DenseReductions(x, y)
    result = _iterate(
        reductions, log_a, log_b, eps, n_iters, anneal, anneal_iters, tol, tau, _squared_diameter(x, y)
    )
    return reductions.plan(result.f, result.g, 1.0 / eps)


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
        grad: legacy name of the dense backends, "unrolled" (the paper's) or "envelope"; ``backend`` wins.
        backend: "unrolled", "envelope", "online" or "keops" (module docstring); None: ``grad``.
        anneal: eps-scaling with symmetric averaged updates.
        anneal_iters: iterations of the eps schedule (default ``n_iters - 1``); the rest run at ``eps``.
        tol: stop once the marginal L1 error is below ``tol`` (checked in the alternating iterations).
        tau: unbalanced transport with KL-relaxed marginals of strength ``tau`` (m^2); None: balanced.
        x_mask: (B, m) bool, False drops the point.
        y_mask: (B, n) bool.
        tile: points per block of the online backend.
        fuse: online backend: fuse the blocks with ``torch.compile`` (None: where it works).
        truncate: online backend: skip the blocks of negligible terms, same result to rounding
            (``plgin_train.losses.truncation``; None: when both clouds have at least 128 points).

    Returns:
        (B,) ``sum_ij P_ij C_ij`` per batch item (0 for an item whose mask leaves no point on a side).
    """
    backend = resolve_backend(grad, backend)
    check_truncate(backend, truncate)
    options = (eps, n_iters, anneal, anneal_iters, tol, tau, tile)
    log_a, empty_x, log_b, empty_y = _validated_log_weights(x, y, x_mask, y_mask, options)
    diameter2 = _squared_diameter(x, y)
    if backend == "unrolled":
        reductions = _DenseReductions(x, y)
        result = _iterate(reductions, log_a, log_b, eps, n_iters, anneal, anneal_iters, tol, tau, diameter2)
        value = (reductions.plan(result.f, result.g, 1.0 / eps) * reductions.cost).sum(dim=(1, 2))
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
                moments = _DenseEnvelope(x_part, y_part) if backend == "envelope" else reductions
                del reductions
                value[items], x_moment[items] = moments.moments(True, result.f, result.g, 1.0 / eps)
                if need_y:
                    y_moment[items] = moments.moments(False, result.f, result.g, 1.0 / eps)[1]
                del moments, result
            return value, x_moment, y_moment

        value = _EnvelopeCost.apply(x, y, solve)
    for empty in (empty_x, empty_y):
        if empty is not None:
            value = torch.where(empty, torch.zeros_like(value), value)
    return value
