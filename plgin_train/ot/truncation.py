"""Kernel truncation for the online Sinkhorn backend: skip the blocks of the cost that cannot matter.

At ``eps = 1e-3`` m^2 on street-scale clouds, a row's log-sum-exp ``logsumexp_j(h_j - C_ij / eps)`` is decided
by a few nearby columns: a term whose squared distance exceeds the nearest one's by 0.04 m^2 is ``e^-40`` below
it. The online backend still evaluates all ``m n`` terms of every half-iteration. Here (Schmitzer 2019,
"Stabilized sparse scaling algorithms for entropy regularized transport problems", section 3) the terms are
skipped block by block, with a bound, so that the result is that of the full sum up to float rounding:

* Each cloud is reordered once per call so that consecutive clusters of ``cluster`` points are compact in space
  (a k-d ordering: sort by the longest axis of the bounding box, halve, repeat). Cluster ``R`` of the rows has a
  bounding box, and ``d2(R, Q)``, the squared distance between the boxes of ``R`` and of column cluster ``Q``,
  is a lower bound of every ``C_ij`` between them.
* At every half-iteration ``ub(R, Q) = max_{j in Q} h_j - d2(R, Q) / eps`` bounds every term of the block from
  above. The block of the columns with the largest bound is reduced exactly first; its row maxima are lower
  bounds ``lb_i`` of the rows' maxima. A block with ``ub(R, Q) < min_{i in R} lb_i - TRUNCATION_NATS`` holds only
  terms below ``e^-40`` of their row's largest, which cannot change a float32 (or float64 to 1e-17) sum of up to
  ``1e6`` terms; the others are reduced by the same fused kernels as the online backend, batched over the active
  block pairs. The shift is the previous log-sum-exp of the same side, which Sinkhorn changes little, so one
  pass suffices where the online backend needs two (maximum, then sum); rows where it is too far from the
  maximum (the sum overflows, or every term fell to the ``exp`` floor) are redone with the exact maximum.
* Where more than ``DENSE_FRACTION`` of the block pairs are active (large eps in an eps-scaling schedule, clouds
  that fit in a few ``sqrt(eps)``, as a fresh network's 0.2 m depth maps do), the dense streamed reduction is
  faster and is used instead, without checking again for the next ``DENSE_SKIP`` reductions of that side.
* The plan moments (value and envelope gradient) skip the blocks whose plan entries are all below
  ``e^PLAN_FLOOR_NATS``: they hold less than ``1e-43`` of the unit mass. The plan is formed column by column
  as in ``plgin_train.ot.online.softmax_moments`` (exact column marginal, a bounded value).

The bound holds for any potentials, so no tolerance is involved (the warm-started shift only changes the
scale the sums are taken at, and is checked): the truncated backend returns the online backend's values and
gradients to rounding (the sums are taken in another order). The denser the clouds relative to ``sqrt(eps)``,
the smaller the fraction of active blocks (docs/wcl.md, Truncation).

Host syncs: the active block pairs are a data-dependent set whose size sets the work's shape, so every
truncated half-iteration reads their count (and whether a warm shift must be redone) on the host, two waits for
the device per half-iteration. The dense online backend (``truncate=False``) defers its checks to one read per
``CHECK_EVERY`` iterations, and the paper's unrolled backend never reads the host.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from plgin_train.ot.core import WEIGHT_CAP, Reductions, block_slices, column_log_masses, exp_floor
from plgin_train.ot.online import block_kernels, sums_in_range

#: A skipped log-sum-exp term is below ``e^-TRUNCATION_NATS`` of its row's largest term.
TRUNCATION_NATS = 40.0
#: Skipped plan entries are below ``e^PLAN_FLOOR_NATS`` (the plan's total mass is 1).
PLAN_FLOOR_NATS = -100.0
#: Above this fraction of active block pairs the dense streamed reduction is used.
DENSE_FRACTION = 0.8
#: After finding most blocks active, the next this many reductions of that side skip the check (a bound pass).
DENSE_SKIP = 8
#: Smallest cluster size; big clouds get larger clusters so that the (B, clusters, clusters) bounds stay small.
MIN_CLUSTER = 32
MAX_CLUSTER_PAIRS = 2**20
#: Relative slack of the box bounds over float rounding of the computed costs (a few ulp).
BOUND_SLACK = 1e-5
#: Per chunk of active block pairs: gathered coordinates (fused) or (chunk, t, t) temporaries (eager), in values.
CHUNK_VALUES = 2**18


def default_cluster(batch: int, m: int, n: int) -> int:
    """Points per cluster: ``MIN_CLUSTER``, or more where ``batch`` (m / c) (n / c) would exceed
    ``MAX_CLUSTER_PAIRS`` block pairs (a multiple of 8)."""
    size = max(MIN_CLUSTER, math.ceil(math.sqrt(batch * m * n / MAX_CLUSTER_PAIRS)))
    return -(-size // 8) * 8


def kd_order(points: Tensor, cluster: int) -> Tensor:
    """(B, N) a permutation of each item's points after which every run of ``cluster`` consecutive points (the
    last one shorter) is compact: a k-d ordering, whose clusters are the leaves of a median split tree.

    Args:
        points: (B, N, D) points.
        cluster: points per cluster.
    """
    batch, size, dims = points.shape
    device = points.device
    order = torch.arange(size, device=device).expand(batch, size).contiguous()
    clusters = -(-size // cluster)
    segments = [(0, clusters)]  # in clusters; every level sorts each segment along its longest axis, then halves it
    while any(end - start > 1 for start, end in segments):
        lengths = torch.tensor([min(end * cluster, size) - start * cluster for start, end in segments], device=device)
        segment = torch.repeat_interleave(torch.arange(len(segments), device=device), lengths)  # (N,)
        ordered = points.gather(1, order.unsqueeze(2).expand(-1, -1, dims))
        index = segment.view(1, -1, 1).expand(batch, -1, dims)
        empty = ordered.new_empty(batch, len(segments), dims)
        low = empty.scatter_reduce(1, index, ordered, "amin", include_self=False)
        high = empty.scatter_reduce(1, index, ordered, "amax", include_self=False)
        extent, axis = (high - low).max(dim=2)  # (B, S)
        low = low.gather(2, axis.unsqueeze(2)).squeeze(2)
        per_point = segment.expand(batch, -1)
        key = ordered.gather(2, axis.gather(1, per_point).unsqueeze(2)).squeeze(2)
        fraction = (key - low.gather(1, per_point)) / extent.gather(1, per_point).clamp_min(1e-30)
        composite = segment.to(torch.float64) + 0.5 * fraction.to(torch.float64)
        order = order.gather(1, composite.argsort(dim=1, stable=True))
        halves = []
        for start, end in segments:
            middle = start + (end - start) // 2
            halves += [(start, end)] if end - start == 1 else [(start, middle), (middle, end)]
        segments = halves
    return order


class Clusters:
    """One cloud, reordered by ``kd_order`` and cut into clusters.

    Attributes:
        order: (B, N) the permutation (position ``p`` of the ordered cloud holds point ``order[b, p]``).
        count: clusters per item ``T``; the last is padded with copies of its last point (same box).
        coords: (B T, D, cluster) contiguous coordinates of every cluster, item-major.
        low, high: (B, T, D) the clusters' bounding boxes.
    """

    def __init__(self, points: Tensor, cluster: int) -> None:
        batch, size, dims = points.shape
        self.batch, self.size, self.cluster = batch, size, cluster
        # A few items at a time: the ordering's temporaries are several copies of the points.
        group = max(1, CHUNK_VALUES // size)
        self.order = torch.cat([kd_order(points[start : start + group], cluster) for start in range(0, batch, group)])
        self.count = -(-size // cluster)
        ordered = self._pad(points.gather(1, self.order.unsqueeze(2).expand(-1, -1, dims)))
        tiles = ordered.view(batch, self.count, cluster, dims)
        self.low, self.high = tiles.amin(dim=2), tiles.amax(dim=2)
        self.coords = tiles.transpose(2, 3).reshape(batch * self.count, dims, cluster).contiguous()

    def _pad(self, ordered: Tensor) -> Tensor:
        pad = self.count * self.cluster - self.size
        return torch.cat([ordered, ordered[:, -1:].expand(-1, pad, *ordered.shape[2:])], dim=1) if pad else ordered

    def gather(self, values: Tensor) -> Tensor:
        """(B T, cluster) per-point values (B, N) in cluster order; padding gets ``-inf`` (no mass)."""
        ordered = values.gather(1, self.order)
        pad = self.count * self.cluster - self.size
        if pad:
            ordered = torch.cat([ordered, ordered.new_full((self.batch, pad), -math.inf)], dim=1)
        return ordered.view(self.batch * self.count, self.cluster)

    def scatter(self, values: Tensor) -> Tensor:
        """(B, N, ...) per-point values back in the input order from (B T, cluster, ...) ones."""
        trailing = values.shape[2:]
        ordered = values.view(self.batch, self.count * self.cluster, *trailing)[:, : self.size]
        index = self.order.view(self.batch, self.size, *(1 for _ in trailing)).expand_as(ordered)
        return torch.empty_like(ordered).scatter_(1, index, ordered)


def box_distances(rows: Clusters, cols: Clusters) -> Tensor:
    """(B, Tr, Tc) squared distances between the clusters' boxes, shrunk by ``BOUND_SLACK``: a lower bound of
    every computed ``C_ij`` between the two clusters. Built in slabs of row clusters, so that the temporaries
    stay small next to the result."""
    batch, t_rows, dims = rows.low.shape
    t_cols = cols.low.shape[1]
    total = rows.low.new_zeros(batch, t_rows, t_cols)
    slab = max(1, CHUNK_VALUES // (batch * t_cols))
    for part in block_slices(t_rows, slab):
        out = total[:, part]
        for k in range(dims):
            # The gap between the intervals along axis k: positive on one side at most.
            gap = torch.maximum(
                rows.low[:, part, None, k] - cols.high[:, None, :, k],
                cols.low[:, None, :, k] - rows.high[:, part, None, k],
            )
            out.add_(gap.clamp_(min=0.0).square_())
    return total.mul_(1.0 - BOUND_SLACK)


def _active_pairs(active: Tensor, t_rows: int) -> tuple[Tensor, Tensor]:
    """The pairs of an active (B Tr, Tc) mask as flat indices into the (B Tr, ...) row cluster and (B Tc, ...)
    column cluster tensors."""
    pairs = active.nonzero()
    row_index = pairs[:, 0]
    return row_index, torch.div(row_index, t_rows, rounding_mode="floor") * active.shape[1] + pairs[:, 1]


class TruncatedReductions:
    """The online backend's reductions with kernel truncation (see the module docstring).

    Args:
        x: (B, m, D) rows' points.
        y: (B, n, D) columns' points.
        dense: the online backend's reductions of the same clouds, the fallback where most blocks are active.
        fused: use the ``torch.compile`` block kernels (as ``dense`` does).
        cluster: points per cluster (default ``default_cluster``).

    Attributes:
        pairs: block pairs reduced so far, and ``total`` those a full reduction would have reduced (statistics).
    """

    def __init__(self, x: Tensor, y: Tensor, dense: Reductions, fused: bool, cluster: int | None = None) -> None:
        x, y = x.detach(), y.detach()
        self.dense, self.fused = dense, fused
        cluster = cluster or default_cluster(x.shape[0], x.shape[1], y.shape[1])
        self.x, self.y = Clusters(x, cluster), Clusters(y, cluster)
        self.distances = box_distances(self.x, self.y)  # (B, Tm, Tn); the column reductions use its transpose
        self.block_max, self.block_sumexp = block_kernels(self.fused)
        self.pairs = 0
        self.total = 0
        #: Calls of each side left to hand to the dense reductions without checking the bounds again.
        self.dense_calls: dict[str, int] = {}
        #: The last log-sum-exp (B T, t) of each side ("row", "col") in cluster order and its ``inv_eps``.
        self.last: dict[str, tuple[Tensor, float]] = {}
        self._bound: Tensor | None = None  # the (B Tm Tn) work buffer of the block bounds

    def _chunk(self, cluster: int, dims: int) -> int:
        per_pair = 2 * dims * cluster if self.fused else cluster * cluster
        return max(1, CHUNK_VALUES // per_pair)

    def _reduce(
        self,
        kernel: str,
        rows: Clusters,
        cols: Clusters,
        h_tiles: Tensor,
        pairs: tuple[Tensor, Tensor],
        shift: Tensor,
        inv: Tensor,
    ) -> Tensor:
        """Block maxima (``kernel = "max"``, combined with ``shift`` as the initial value) or sums of
        exponentials shifted by ``shift`` (``"sumexp"``) over the given (row cluster, column cluster) pairs,
        reduced per row: (B Tr, t)."""
        row_index, col_index = pairs
        out = shift.clone() if kernel == "max" else torch.zeros_like(shift)
        floor = exp_floor(h_tiles.dtype)
        for part in block_slices(len(row_index), self._chunk(rows.cluster, rows.coords.shape[1])):
            rows_part, cols_part = row_index[part], col_index[part]
            x_part, y_part = rows.coords.index_select(0, rows_part), cols.coords.index_select(0, cols_part)
            h_part = h_tiles.index_select(0, cols_part)
            if kernel == "max":
                maxima = self.block_max(x_part, y_part, h_part, inv)
                out.scatter_reduce_(0, rows_part.unsqueeze(1).expand_as(maxima), maxima, "amax")
            else:
                sums = self.block_sumexp(x_part, y_part, h_part, shift.index_select(0, rows_part), inv, floor)
                out.index_add_(0, rows_part, sums)
        return out

    def _lse(
        self, side: str, rows: Clusters, cols: Clusters, distances: Tensor, h: Tensor, inv_eps: float
    ) -> Tensor | None:
        """(B, N_rows) ``logsumexp_j(h_j - C_ij inv_eps)`` over the active blocks, or None when most are."""
        batch, t_rows, t_cols = distances.shape
        if self.dense_calls.get(side, 0) > 0:
            # Most blocks were active a moment ago, and potentials (and eps, when annealing) change slowly.
            self.dense_calls[side] -= 1
            self.pairs += distances.numel()
            self.total += distances.numel()
            return None
        inv = torch.full((), inv_eps, dtype=h.dtype, device=h.device)  # a fill, not a host-to-device copy
        h_tiles = cols.gather(h)  # (B Tc, t)
        # (B, Tr, Tc), contiguous even for the transposed distances of the column reductions, in a buffer that
        # every reduction reuses (a new one per half-iteration fragments the heap).
        if self._bound is None or self._bound.dtype != h.dtype:
            self._bound = h.new_empty(distances.numel())
        bound = torch.sub(
            h_tiles.amax(dim=1).view(batch, 1, t_cols),
            distances,
            alpha=inv_eps,
            out=self._bound.view(batch, t_rows, t_cols),
        )
        # Exact maxima over each row cluster's most promising column cluster: lower bounds of the row maxima.
        best = (bound.argmax(dim=2) + torch.arange(batch, device=h.device).unsqueeze(1) * t_cols).view(-1)
        every_row = torch.arange(batch * t_rows, device=h.device)
        lower = self._reduce(
            "max",
            rows,
            cols,
            h_tiles,
            (every_row, best),
            h_tiles.new_full((batch * t_rows, rows.cluster), -math.inf),
            inv,
        )
        active = bound.view(batch * t_rows, t_cols) >= (lower.amin(dim=1) - TRUNCATION_NATS).unsqueeze(1)
        count = int(active.count_nonzero())
        self.total += active.numel()
        if count > DENSE_FRACTION * active.numel():
            self.pairs += active.numel()
            self.last.pop(side, None)
            self.dense_calls[side] = DENSE_SKIP
            return None
        self.pairs += count
        pairs = _active_pairs(active, t_rows)
        row_index = pairs[0]
        # The shift: the previous log-sum-exp of this side at the same eps, which Sinkhorn changes little,
        # so one pass suffices; without one, or where it turns out too far from the maximum (the sum overflows,
        # or every term fell to the floor), the exact maximum over the active blocks.
        previous = self.last.get(side)
        if previous is None or previous[1] != inv_eps:  # none yet, or annealing changed eps
            shift = self._reduce("max", rows, cols, h_tiles, pairs, lower, inv)
            totals = self._reduce("sumexp", rows, cols, h_tiles, pairs, shift, inv)
        else:
            shift = previous[0]
            totals = self._reduce("sumexp", rows, cols, h_tiles, pairs, shift, inv)
            redo = ~sums_in_range(totals).all(dim=1)  # (B Tr,) row clusters
            if bool(redo.any()):
                keep = redo.index_select(0, row_index)
                subset = (pairs[0][keep], pairs[1][keep])
                exact = self._reduce("max", rows, cols, h_tiles, subset, lower, inv)
                shift = torch.where(redo.unsqueeze(1), exact, shift)
                totals = torch.where(
                    redo.unsqueeze(1), self._reduce("sumexp", rows, cols, h_tiles, subset, shift, inv), totals
                )
        lse = totals.log_().add_(shift)
        self.last[side] = (lse, inv_eps)
        return rows.scatter(lse)

    def row_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        lse = self._lse("row", self.x, self.y, self.distances, h, inv_eps)
        return self.dense.row_lse(h, inv_eps) if lse is None else lse

    def col_lse(self, h: Tensor, inv_eps: float) -> Tensor:
        lse = self._lse("col", self.y, self.x, self.distances.transpose(1, 2), h, inv_eps)
        return self.dense.col_lse(h, inv_eps) if lse is None else lse

    @torch.no_grad()
    def moments(
        self, f: Tensor, log_b: Tensor, kappa: float, inv_eps: float, need_y: bool
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """``softmax_moments`` (``plgin_train.ot.online``) over the blocks that hold plan mass above
        ``e^PLAN_FLOOR_NATS``: value (B,), rows' moment (B, m, D), columns' moment (B, n, D) or None."""
        shift = self.col_lse(f, inv_eps)  # the columns' log-sum-exps: the weights' shift and the blocks' bound
        self.last.clear()  # the iteration is over: its warm starts and work buffer are not needed any more
        self._bound = None
        rows, cols, distances = self.x, self.y, self.distances
        batch, t_rows, t_cols = distances.shape
        dims, cluster = rows.coords.shape[1:]
        floor = exp_floor(f.dtype)
        f_tiles = rows.gather(f)
        # Padding columns get shift 0 and no mass (their log weight is -inf), so that nothing is inf - inf.
        s_tiles = cols.gather(shift).nan_to_num(neginf=0.0)
        log_m = column_log_masses(cols.gather(log_b), kappa, s_tiles)  # the columns' masses up to rounding
        bound = f_tiles.amax(dim=1).view(batch, t_rows, 1) + (log_m - s_tiles).amax(dim=1).view(batch, 1, t_cols)
        active = bound.sub_(distances, alpha=inv_eps).view(batch * t_rows, t_cols) >= PLAN_FLOOR_NATS
        row_index, col_index = _active_pairs(active, t_rows)
        parts = block_slices(len(row_index), max(1, CHUNK_VALUES // (dims * cluster * cluster)))

        def block(part: slice) -> tuple[Tensor, Tensor, Tensor]:
            """(c, D, t, t) differences ``x_i - y_j``, costs and weights ``e_ij`` of a chunk of active pairs: the
            same operations in both passes, so that the second sees the first one's weights."""
            rows_part, cols_part = row_index[part], col_index[part]
            difference = rows.coords.index_select(0, rows_part).unsqueeze(3) - cols.coords.index_select(
                0, cols_part
            ).unsqueeze(2)
            cost = difference.square().sum(dim=1)
            weight = torch.sub(f_tiles.index_select(0, rows_part).unsqueeze(2), cost, alpha=inv_eps)
            weight.sub_(s_tiles.index_select(0, cols_part).unsqueeze(1)).clamp_(min=floor, max=WEIGHT_CAP).exp_()
            return difference, cost, weight

        # Per column: the sums of the weights, of weight x cost and of weight x (y_j - x_i), over the active rows.
        total = f.new_zeros(batch * t_cols, cluster)
        column_cost = torch.zeros_like(total)
        column_moment = f.new_zeros(batch * t_cols, cluster, dims) if need_y else None
        for part in parts:
            difference, cost, weight = block(part)
            cols_part = col_index[part]
            total.index_add_(0, cols_part, weight.sum(dim=1))
            column_cost.index_add_(0, cols_part, weight.mul(cost).sum(dim=1))
            if column_moment is not None:
                towards_y = difference.mul(weight.unsqueeze(1)).sum(dim=2).neg_()  # (c, D, t): sum_i e_ij (y_j - x_i)
                column_moment.index_add_(0, cols_part, towards_y.transpose(1, 2))
        # Columns without an active block (padding) have no mass: 0 / 1 instead of 0 / 0.
        covered = total > 0
        total = torch.where(covered, total, torch.ones_like(total))
        masses = torch.exp(column_log_masses(cols.gather(log_b), kappa, s_tiles + total.log()))
        scale = torch.where(covered, masses, 0.0) / total
        value = (scale * column_cost).sum(dim=1).view(batch, t_cols).sum(dim=1)
        y_moment = None if column_moment is None else cols.scatter(column_moment.mul_(scale.unsqueeze(2)))
        x_moment = f.new_zeros(batch * t_rows, cluster, dims)
        for part in parts:
            difference, _, weight = block(part)
            weight.mul_(scale.index_select(0, col_index[part]).unsqueeze(1))
            x_moment.index_add_(0, row_index[part], difference.mul_(weight.unsqueeze(1)).sum(dim=3).transpose(1, 2))
        return value, rows.scatter(x_moment), y_moment
