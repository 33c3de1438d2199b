"""The streamed reductions (backend "online"): the cost is recomputed block by block from the coordinates, the
blocks fused by ``torch.compile`` where it works; ``plgin_train.ot.truncation`` skips the negligible ones."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import torch
from torch import Tensor

from plgin_train.ot.core import WEIGHT_CAP, block_slices, column_log_masses, exp_floor

#: Default points per block of the online backend: fused blocks never materialise, so they can be large;
#: an eager block materialises a few (B, tile, tile) temporaries, so it is kept within the CPU's L2 cache.
FUSED_TILE = 4096
EAGER_TILE = 256
#: A sum of exponentials shifted by a guess of its log (``streamed_logsumexp``) is kept when within these bounds:
#: ``e^60`` is far from float32's overflow (``e^88``) for up to 10^7 terms, and above ``e^-40`` the terms raised
#: to the ``exp`` floor (``e^-86`` each, at most 10^7 of them) change it by less than 1e-13 relative.
WARM_LOW = math.exp(-40.0)
WARM_HIGH = math.exp(60.0)


def block_cost(xt: Tensor, yt: Tensor, out: Tensor | None = None, scratch: Tensor | None = None) -> Tensor:
    """(B, p, q) squared distances in difference form between (B, D, p) and (B, D, q) coordinate blocks.

    With ``out`` (and ``scratch``), (B, p, q) buffers, the costs are written into ``out`` and no block-sized
    tensor is allocated; without them (the compiled kernels) the result is a new tensor.
    """
    cost = torch.sub(xt[:, 0, :, None], yt[:, 0, None, :], out=out).square_()
    for k in range(1, xt.shape[1]):
        cost.add_(torch.sub(xt[:, k, :, None], yt[:, k, None, :], out=scratch).square_())
    return cost


def _block_max(xt: Tensor, yt: Tensor, h: Tensor, inv_eps: Tensor) -> Tensor:
    """(B, p) ``max_j(h_j - C_ij inv_eps)`` over one block; ``inv_eps`` is a 0-d tensor so that a compiled
    kernel serves every eps of an annealing schedule."""
    return block_cost(xt, yt).mul_(-inv_eps).add_(h.unsqueeze(1)).amax(dim=2)


def _block_sumexp(xt: Tensor, yt: Tensor, h: Tensor, shift: Tensor, inv_eps: Tensor, floor: float) -> Tensor:
    """(B, p) ``sum_j exp(max(h_j - C_ij inv_eps - shift_i, floor))`` over one block.

    A single reduction of a pointwise expression, so ``torch.compile`` fuses it into one loop that keeps
    nothing but the (B, p) sums."""
    argument = block_cost(xt, yt).mul_(-inv_eps).add_(h.unsqueeze(1)).sub_(shift.unsqueeze(2))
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
            # it here keeps that compilation out of the iteration).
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
                f"({type(error).__name__}: {error}); using eager blocks, which are slower (fused blocks need a "
                f"C++ compiler on the CPU, Triton on the GPU)",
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


def sums_in_range(total: Tensor) -> Tensor:
    """Which sums of exponentials shifted by a guess can be kept (``WARM_LOW < total < WARM_HIGH``, elementwise)."""
    return (total > WARM_LOW) & (total < WARM_HIGH)


def streamed_logsumexp(
    xt: Tensor,
    yt: Tensor,
    h: Tensor,
    inv_eps: float,
    tile: int,
    fused: bool,
    guess: Tensor | None = None,
    checks: list[Tensor] | None = None,
) -> Tensor:
    """``logsumexp_j(h_j - |x_i - y_j|^2 inv_eps)`` without materialising the (B, m, n) argument.

    Two passes over blocks of ``tile`` columns (and, eager, ``tile`` rows): the exact row maximum, then the sum
    of shifted exponentials. Fused blocks keep only (B, m) partial results; an eager block materialises a few
    (B, tile, tile) temporaries. With a ``guess`` of the result (Sinkhorn's previous log-sum-exp of the same
    side, which an iteration changes little) the sums are shifted by it instead, one pass; a row block where it
    is too far off (a sum outside ``[WARM_LOW, WARM_HIGH]``: it could have overflowed, or every term fell to
    the ``exp`` floor) is redone with the exact maximum. That test is a host read (a wait for the device) per row
    block; with a ``checks`` list it is deferred instead: the warm result is returned as is and a 0-d bool tensor
    (True: every sum was in range) is appended, for the caller to read later and to redo the work if it is False.

    Args:
        xt: (B, D, m) coordinates of the points reduced for (transposed, contiguous).
        yt: (B, D, n) coordinates of the points reduced over.
        h: (B, n) potentials (``-inf`` for masked points, not all of them).
        inv_eps: ``1 / eps``.
        tile: points per block.
        fused: use the ``torch.compile`` kernels (see ``fusion_available``).
        guess: (B, m) finite shifts, or None.
        checks: where to append the deferred range checks of the warm-started sums; None: test them at once.

    Returns:
        (B, m) the log-sum-exps.
    """
    block_max, block_sumexp = block_kernels(fused)
    inv = torch.full((), inv_eps, dtype=xt.dtype, device=xt.device)  # a fill, not a host-to-device copy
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
            if checks is not None:
                checks.append(sums_in_range(total).all())
                results.append(total.log_().add_(shift))
                continue
            if bool(sums_in_range(total).all()):
                results.append(total.log_().add_(shift))
                continue
        shift = block_max(x_block, y_blocks[0], h_blocks[0], inv)
        for y_block, h_block in zip(y_blocks[1:], h_blocks[1:]):
            shift = torch.maximum(shift, block_max(x_block, y_block, h_block, inv))
        results.append(sums(x_block, shift).log_().add_(shift))
    return results[0] if len(results) == 1 else torch.cat(results, dim=1)


@torch.no_grad()
def softmax_moments(
    xt: Tensor,
    yt: Tensor,
    f: Tensor,
    log_b: Tensor,
    kappa: float,
    inv_eps: float,
    tile: int | None,
    shift: Tensor | None = None,
    need_y: bool = True,
) -> tuple[Tensor, Tensor, Tensor | None]:
    """The value and envelope moments of the plan with exact column marginal, ``P_ij = m_j softmax_i(f_i - C_ij
    inv_eps)`` (``plgin_train.ot.core``), block by block (not differentiable: ``_EnvelopeCost`` turns them into
    the envelope gradient).

    For every block of columns: the weights ``e_ij = exp(f_i - C_ij inv_eps - s_j)``, exponents clamped to
    ``[floor, WEIGHT_CAP]``, with ``s_j`` the columns' ``shift`` (or their maximum, a pass of its own); then
    ``S_j = sum_i e_ij`` and the column sums of ``e C`` and ``e (y - x)`` in one pass, so that ``value =
    sum_j m_j (sum_i e_ij C_ij) / S_j`` is a convex combination of costs by construction; then the rows' moment
    from the same weights (recomputed by the same code) times ``m_j / S_j``.

    Args:
        xt: (B, D, m) coordinates of the rows' points.
        yt: (B, D, n) coordinates of the columns' points.
        f: (B, m) row potentials (``-inf`` for dropped points).
        log_b: (B, n) log column weights.
        kappa: the update's damping (1 balanced, ``tau / (tau + eps)`` unbalanced).
        inv_eps: ``1 / eps``.
        tile: points per block along each axis; None: one block (three (B, m, n) buffers).
        shift: (B, n) finite shifts near the columns' log-sum-exps (the iteration's last one), or None.
        need_y: also return the columns' moment.

    Returns:
        value: (B,) ``sum_ij P_ij C_ij``.
        x_moment: (B, D, m) ``sum_j P_ij (x_i - y_j)`` (difference form: no cancellation on far coordinates).
        y_moment: (B, D, n) ``sum_i P_ij (y_j - x_i)``, or None.
    """
    batch, dims, m = xt.shape
    n = yt.shape[2]
    floor = exp_floor(xt.dtype)
    value = xt.new_zeros(batch)
    x_moment = xt.new_zeros(batch, dims, m)
    y_moment = xt.new_zeros(batch, dims, n) if need_y else None
    row_tile, col_tile = min(tile or m, m), min(tile or n, n)
    rows_blocks = block_slices(m, row_tile)
    # Block buffers reused by every block (fresh block-sized temporaries fragment the CPU heap).
    work = xt.new_empty(3, batch, row_tile, col_tile)

    def block(rows: slice, cols: slice, s: Tensor | None) -> tuple[Tensor, Tensor]:
        """The block's costs and arguments ``f_i - C_ij inv_eps`` (``s`` None) or weights ``e_ij``: always the
        same operations, so that the weights of the two passes below are the same numbers."""
        x_block, y_block = xt[:, :, rows], yt[:, :, cols]
        p, q = x_block.shape[2], y_block.shape[2]
        cost = block_cost(x_block, y_block, out=work[0, :, :p, :q], scratch=work[2, :, :p, :q])
        plan = work[1, :, :p, :q]
        torch.sub(f[:, rows, None], cost, alpha=inv_eps, out=plan)
        if s is not None:
            plan.sub_(s.unsqueeze(1)).clamp_(min=floor, max=WEIGHT_CAP).exp_()
        return cost, plan

    for cols in block_slices(n, col_tile):
        y_block = yt[:, :, cols]
        if shift is None:
            s = torch.stack([block(rows, cols, None)[1].amax(dim=1) for rows in rows_blocks]).amax(dim=0)
        else:
            s = shift[:, cols]
        # Dropped rows (f = -inf) make -inf arguments; a column always has a valid row, so s is finite.
        total = xt.new_zeros(batch, y_block.shape[2])
        column_cost = torch.zeros_like(total)
        column_moment = xt.new_zeros(batch, dims, y_block.shape[2]) if need_y else None
        for rows in rows_blocks:
            cost, plan = block(rows, cols, s)
            total += plan.sum(dim=1)
            column_cost += (plan * cost).sum(dim=1)
            if column_moment is not None:
                scratch = work[2, :, : plan.shape[1], : plan.shape[2]]
                for k in range(dims):
                    difference = torch.sub(y_block[:, k, None, :], xt[:, k, rows, None], out=scratch)
                    column_moment[:, k] += difference.mul_(plan).sum(dim=1)
        # The column masses over S_j: the plan is e_ij m_j / S_j.
        scale = torch.exp(column_log_masses(log_b[:, cols], kappa, s + torch.log(total))) / total
        value += (scale * column_cost).sum(dim=1)
        if column_moment is not None:
            y_moment[:, :, cols] = column_moment * scale.unsqueeze(1)
        for rows in rows_blocks:
            # With a single block of rows its weights are still in the buffer.
            plan = plan if len(rows_blocks) == 1 else block(rows, cols, s)[1]
            plan.mul_(scale.unsqueeze(1))
            scratch = work[2, :, : plan.shape[1], : plan.shape[2]]
            for k in range(dims):
                difference = torch.sub(xt[:, k, rows, None], y_block[:, k, None, :], out=scratch)
                x_moment[:, k, rows] += difference.mul_(plan).sum(dim=2)
    return value, x_moment, y_moment


class OnlineReductions:
    """The Sinkhorn reductions streamed over blocks of the cost (backend "online")."""

    def __init__(self, x: Tensor, y: Tensor, tile: int | None, fuse: bool | None) -> None:
        self._points = (x.detach(), y.detach())
        self._transposed: tuple[Tensor, Tensor] | None = None
        #: The last log-sum-exp of each side ("row", "col") and its ``inv_eps``: the next one's shift.
        self.last: dict[str, tuple[Tensor, float]] = {}
        self.fused = fusion_available(x.device, x.dtype) if fuse is None else fuse
        self.tile = tile or (FUSED_TILE if self.fused else EAGER_TILE)
        #: Deferred warm-start checks of the current window (``begin_window``), None outside one.
        self.checks: list[Tensor] | None = None

    def begin_window(self) -> dict:
        """Start deferring the warm-start checks (``streamed_logsumexp``'s ``checks``); returns the state that
        ``redo_window`` restores."""
        self.checks = []
        return dict(self.last)

    def end_window(self) -> Tensor | None:
        """0-d bool: every warm-started sum since ``begin_window`` was in range (None: none was warm-started)."""
        checks, self.checks = self.checks, None
        return torch.stack(checks).all() if checks else None

    def redo_window(self, saved: dict) -> None:
        """Back to the shifts of ``begin_window`` before the window's iterations are recomputed, with every
        warm-started sum tested at once (the rare path: a sum out of range)."""
        self.last = dict(saved)
        self.checks = None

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
        lse = streamed_logsumexp(rows, cols, h, inv_eps, self.tile, self.fused, guess, self.checks)
        self.last[side] = (lse, inv_eps)
        return lse

    def row_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        return self._lse("row", self.xt, self.yt, h, inv_eps)

    def col_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        return self._lse("col", self.yt, self.xt, h, inv_eps)

    def moments(
        self, f: Tensor, log_b: Tensor, kappa: float, inv_eps: float, need_y: bool
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """``softmax_moments`` in eager blocks, shifted by the columns' log-sum-exp of ``f``, one more reduction
        (it is the iteration's last one, warm-started), and the moments as (B, N, D)."""
        shift = self.col_lse(f, inv_eps)
        self.last.clear()  # the iteration is over
        value, x_moment, y_moment = softmax_moments(
            self.xt, self.yt, f, log_b, kappa, inv_eps, min(self.tile, EAGER_TILE), shift, need_y
        )
        return value, x_moment.transpose(1, 2), None if y_moment is None else y_moment.transpose(1, 2)
