"""Tests of the Sinkhorn backends and options: same values and gradients across backends, block sizes,
memory that does not grow with the iterations, eps-scaling against exact OT, early stopping, unbalanced
transport and masks (each against an independent computation written out here)."""

from __future__ import annotations

import math
import sys
import warnings

import numpy as np
import ot
import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from plgin_train.data import synthetic
from plgin_train.ot import (
    keops_available,
    online,
    sinkhorn,
    sinkhorn_cost,
    sinkhorn_plan,
    sinkhorn_potentials,
    squared_distances,
)

#: One intra-op thread for the (B, m, n) reductions (``tests/losses/conftest.py``).
pytestmark = pytest.mark.usefixtures("one_thread")


#: (backend, extra keyword arguments): every engine the machine can run; "keops" where pykeops is installed.
ENGINES = [
    ("unrolled", {}),
    ("envelope", {}),
    ("online", {"fuse": True}),
    ("online", {"fuse": False, "tile": 16}),
] + ([("keops", {})] if keops_available() else [])
#: The engines whose gradient is the envelope gradient.
ENVELOPE_ENGINES = [engine for engine in ENGINES if engine[0] != "unrolled"]


def engine_id(engine: tuple[str, dict]) -> str:
    backend, options = engine
    return backend + "".join(f"-{k}{v}" for k, v in options.items())


def road_like_clouds(batch: int, points: int, seed: int, extra: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """float64 clouds like a back-projected street patch: rays in a 34 x 34 degree cone at depths 5-15 m; y is x
    with 3 % depth noise along the rays, turned by 0.5 degrees about the vertical axis and moved by (0.1, 0, 0.3)
    m (the perturbation of ``street_pair``). Nearest neighbours are ~0.35 m apart, comparable to the noise, so the
    plan is far from a permutation. ``extra`` more points are appended to y."""
    generator = torch.Generator().manual_seed(seed)
    total = points + extra
    rays = torch.cat(
        [
            torch.rand(batch, total, 2, generator=generator, dtype=torch.float64) * 0.6 - 0.3,
            torch.ones(batch, total, 1, dtype=torch.float64),
        ],
        dim=-1,
    )
    depth = 5.0 + 10.0 * torch.rand(batch, total, 1, generator=generator, dtype=torch.float64)
    noise = 1.0 + 0.03 * torch.randn(batch, total, 1, generator=generator, dtype=torch.float64)
    angle = math.radians(0.5)
    rotation = torch.tensor(
        [[math.cos(angle), 0.0, math.sin(angle)], [0.0, 1.0, 0.0], [-math.sin(angle), 0.0, math.cos(angle)]],
        dtype=torch.float64,
    )
    y = (rays * depth * noise) @ rotation.T + torch.tensor([0.1, 0.0, 0.3], dtype=torch.float64)
    return (rays * depth)[:, :points].contiguous(), y


def street_pair(frame: int) -> tuple[torch.Tensor, torch.Tensor]:
    """float64 (1, 832, 3) clouds as WCL sees them (as in scripts/bench_wcl.py): the synthetic street (road, walls,
    parked cars; sky and everything beyond capped at 80 m) rendered at 128 x 416 from frame ``frame`` of drive 0,
    back-projected on the paper's grid (every 16th row, 4th column); y is x with 3 % depth noise along the rays,
    turned by 0.5 degrees about the vertical axis and moved by (0.1, 0, 0.3) m."""
    calib = synthetic.make_calibration(128, 416)
    poses = synthetic.drive_trajectory(0, 0, 40)
    scene = synthetic.build_scene(0, 0, poses[:, 0, 3].min() - 40.0, poses[:, 0, 3].max() + 150.0)
    world_T_cam = poses[frame] @ np.linalg.inv(calib.rect_T_velo(2))
    _, depth = synthetic.render_view(scene, world_T_cam, calib.K, 128, 416, supersample=1)
    depth = torch.from_numpy(np.where(depth > 0, np.minimum(depth, 80.0), 80.0)).double()[::16, ::4]
    v, u = torch.meshgrid(
        torch.arange(0.0, 128.0, 16, dtype=torch.float64),
        torch.arange(0.0, 416.0, 4, dtype=torch.float64),
        indexing="ij",
    )
    K = torch.from_numpy(calib.K)
    rays = torch.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], torch.ones_like(u)], -1).reshape(-1, 3)
    depth = depth.reshape(-1, 1)
    generator = torch.Generator().manual_seed(frame)
    noise = 1.0 + 0.03 * torch.randn(depth.shape, generator=generator, dtype=torch.float64)
    angle = math.radians(0.5)
    rotation = torch.tensor(
        [[math.cos(angle), 0.0, math.sin(angle)], [0.0, 1.0, 0.0], [-math.sin(angle), 0.0, math.cos(angle)]],
        dtype=torch.float64,
    )
    y = (rays * depth * noise) @ rotation.T + torch.tensor([0.1, 0.0, 0.3], dtype=torch.float64)
    return (rays * depth)[None], y[None]


def lattice(spacing: float, count: int = 27) -> torch.Tensor:
    """(count, 3) float64 points of a 3x3x3 lattice with the given spacing."""
    axis = torch.arange(3, dtype=torch.float64) * spacing
    return torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), dim=-1).reshape(-1, 3)[:count]


def value_and_gradients(engine, x, y, **options) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    backend, extra = engine
    x = x.clone().requires_grad_(True)
    y = y.clone().requires_grad_(True)
    value = sinkhorn_cost(x, y, backend=backend, **extra, **options)
    grad_x, grad_y = torch.autograd.grad(value.sum(), (x, y))
    return value.detach(), grad_x, grad_y


#: Option sets under which every backend must agree (the masks are drawn in the test).
OPTION_SETS = {
    "paper": {},
    "anneal": {"anneal": True, "anneal_iters": 20},
    "unbalanced": {"tau": 0.05},
    "masked": {"masked": True},
    "tol": {"tol": 1e-3, "eps": 3.0, "n_iters": 200},
}


@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
@pytest.mark.parametrize("engine", ENGINES[1:], ids=engine_id)
def test_every_backend_gives_the_unrolled_value(engine: tuple[str, dict], options: dict) -> None:
    """All backends run the same iteration; only the reductions differ (materialised, streamed in blocks,
    compiled, KeOps), so after the same iterations the value <P, C> agrees with "unrolled" to float64 rounding
    (1e-10 relative) — also unconverged (eps = 1e-3, 30 iterations on a pair whose plan needs thousands), with
    annealing, unbalanced marginals, masks, and an early stop (which must then stop at the same iteration)."""
    options = dict(options)
    x, y = road_like_clouds(2, 37, seed=0, extra=4)
    if options.pop("masked", False):
        generator = torch.Generator().manual_seed(1)
        options["x_mask"] = torch.rand(2, 37, generator=generator) > 0.3
        options["y_mask"] = torch.rand(2, 41, generator=generator) > 0.3
    options.setdefault("eps", 1e-3)
    options.setdefault("n_iters", 30)
    expected = sinkhorn_cost(x, y, backend="unrolled", **options)
    actual = sinkhorn_cost(x, y, backend=engine[0], **engine[1], **options)
    torch.testing.assert_close(actual, expected, rtol=1e-10, atol=0.0)
    if "tol" in options:
        backend_options = {k: v for k, v in options.items() if k not in ("eps", "n_iters")}
        iterations = {
            b: sinkhorn_potentials(x, y, options["eps"], options["n_iters"], backend=b, **o, **backend_options)
            for b, o in (("unrolled", {}), engine)
        }
        counts = {b: r.iterations for b, r in iterations.items()}
        assert len(set(counts.values())) == 1 and counts["unrolled"] < options["n_iters"], counts


@pytest.mark.parametrize("engine", ENVELOPE_ENGINES, ids=engine_id)
def test_envelope_gradients_agree_across_backends(engine: tuple[str, dict]) -> None:
    """The envelope gradient 2 sum_j P_ij (x_i - y_j) (and its y counterpart) of the same final plan is the same
    vector whichever engine reduces it; unconverged plan (eps = 1e-3, 30 iterations), m != n, float64: 1e-9."""
    x, y = road_like_clouds(2, 30, seed=2, extra=5)
    _, ex, ey = value_and_gradients(("envelope", {}), x, y, eps=1e-3, n_iters=30)
    _, gx, gy = value_and_gradients(engine, x, y, eps=1e-3, n_iters=30)
    torch.testing.assert_close(gx, ex, rtol=1e-9, atol=1e-14)
    torch.testing.assert_close(gy, ey, rtol=1e-9, atol=1e-14)


@pytest.mark.parametrize("engine", ENGINES, ids=engine_id)
def test_all_gradients_equal_the_converged_one_on_an_easy_pair(engine: tuple[str, dict]) -> None:
    """On well-separated points (1 m lattice, 5 cm noise, eps = 0.01) 100 iterations converge and the plan is the
    optimal permutation up to exp(-~90): its entropy is constant to that precision, so unrolled and envelope
    gradients coincide and equal the closed form 2 (x_i - y_sigma(i)) / m of the identity matching (m = 8)."""
    generator = torch.Generator().manual_seed(9)
    points = lattice(1.0, 8)
    x = points[None]
    y = (points + 0.05 * torch.randn(points.shape, generator=generator, dtype=torch.float64))[None]
    value, gx, gy = value_and_gradients(engine, x, y, eps=0.01, n_iters=100)
    torch.testing.assert_close(gx, 2.0 * (x - y) / 8, rtol=1e-8, atol=1e-12)
    torch.testing.assert_close(gy, 2.0 * (y - x) / 8, rtol=1e-8, atol=1e-12)
    torch.testing.assert_close(value, (x - y).square().sum((1, 2)) / 8, rtol=1e-8, atol=0.0)


def test_unrolled_and_envelope_differ_where_unconverged() -> None:
    """Where 100 iterations have not converged (eps = 1e-3 on the road-like pair) the unrolled gradient is not
    the envelope gradient (scripts/bench_wcl.py's gradient cosine column compares them on street clouds): the
    backends are not silently the same computation."""
    x, y = road_like_clouds(1, 100, seed=0)
    _, unrolled, _ = value_and_gradients(("unrolled", {}), x, y, eps=1e-3, n_iters=100)
    _, envelope, _ = value_and_gradients(("envelope", {}), x, y, eps=1e-3, n_iters=100)
    cosine = torch.nn.functional.cosine_similarity(unrolled.flatten(), envelope.flatten(), dim=0)
    assert cosine < 0.999


@pytest.mark.parametrize("fuse", [False, True])
def test_online_block_size_does_not_change_the_result(fuse: bool) -> None:
    """Blocks of 2, 7, 16 and 1000 points (m = 45, n = 38: ragged last blocks, and one block for all) only
    reorder the sums: values and gradients agree to float64 rounding (1e-12 relative), fused or eager."""
    x, y = road_like_clouds(2, 38, seed=4, extra=7)
    x, y = y, x  # m = 45 rows, n = 38 columns
    results = [
        value_and_gradients(("online", {"fuse": fuse, "tile": tile}), x, y, eps=1e-3, n_iters=20)
        for tile in (2, 7, 16, 1000)
    ]
    for other in results[1:]:
        for a, b in zip(other, results[0]):
            torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-16)


@pytest.mark.parametrize("backend", ["envelope", "online"])
def test_envelope_gradient_survives_retained_graphs(backend: str) -> None:
    """The envelope backward scales the saved moments in place unless the graph is retained: two backwards
    with ``retain_graph=True`` give the same gradients, and a last one without it (the in-place path) gives
    them scaled by its output gradient."""
    x, y = road_like_clouds(2, 25, seed=16, extra=5)
    x.requires_grad_(True)
    y.requires_grad_(True)
    value = sinkhorn_cost(x, y, eps=1e-2, n_iters=30, backend=backend)
    first = torch.autograd.grad(value.sum(), (x, y), retain_graph=True)
    second = torch.autograd.grad(value.sum(), (x, y), retain_graph=True)
    last = torch.autograd.grad((3.0 * value).sum(), (x, y))
    for a, b, c in zip(first, second, last):
        assert torch.equal(a, b)
        torch.testing.assert_close(c, 3.0 * a, rtol=1e-14, atol=0.0)
    with pytest.raises(RuntimeError, match="backward through the graph a second time"):
        torch.autograd.grad(value.sum(), (x, y))


@pytest.mark.parametrize("fuse", [False, True])
def test_streamed_logsumexp_guess_is_only_a_shift(fuse: bool) -> None:
    """A guess of the result replaces the maximum pass; a good guess (the result itself plus up to 20 nats) and a
    wrong one (off by +-500 nats on some rows, so that those sums overflow or vanish and are redone) give
    ``torch.logsumexp`` over the materialised argument, to float32 rounding."""
    x, y = road_like_clouds(2, 40, seed=14, extra=9)
    xt, yt = x.float().transpose(1, 2).contiguous(), y.float().transpose(1, 2).contiguous()
    generator = torch.Generator().manual_seed(15)
    h = 50.0 * torch.randn(2, 49, generator=generator)
    expected = torch.logsumexp(h.double().unsqueeze(1) - squared_distances(x, y) * 1e3, dim=2).float()
    tile = 16
    plain = online.streamed_logsumexp(xt, yt, h, 1e3, tile, fuse)
    torch.testing.assert_close(plain, expected, rtol=1e-6, atol=1e-2)
    near = expected + 20.0 * torch.rand(2, 40, generator=generator)
    signs = torch.sign(torch.randn(2, 40, generator=generator))
    far = expected + 500.0 * signs * (torch.rand(2, 40, generator=generator) > 0.5)
    for guess in (near, far):
        torch.testing.assert_close(
            online.streamed_logsumexp(xt, yt, h, 1e3, tile, fuse, guess), expected, rtol=1e-6, atol=1e-2
        )


@pytest.mark.parametrize(
    "options", [{}, {"anneal": True, "anneal_iters": 10}, {"masked": True}], ids=["paper", "anneal", "masked"]
)
def test_online_groups_of_items_do_not_change_the_result(options: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    """The online backend's sinkhorn_cost solves a large batch in groups of items (here ``GROUP_POINTS`` = 200
    points: groups of 2, 2, 1 of 5 items of 45 + 38 points): the items are independent and the annealing schedule
    is the whole batch's, so values and gradients equal those of one group to float64 rounding."""
    x, y = road_like_clouds(5, 38, seed=12, extra=7)
    x, y = y, x
    options = dict(options)
    if options.pop("masked", False):
        generator = torch.Generator().manual_seed(13)
        options |= {
            "x_mask": torch.rand(5, 45, generator=generator) > 0.3,
            "y_mask": torch.rand(5, 38, generator=generator) > 0.3,
        }
    whole = value_and_gradients(("online", {}), x, y, eps=1e-3, n_iters=20, **options)
    monkeypatch.setattr(sinkhorn, "GROUP_POINTS", 200)
    solved = []
    iterate = sinkhorn._iterate

    def recording_iterate(reductions, log_a, *args):
        solved.append(log_a.shape[0])
        return iterate(reductions, log_a, *args)

    monkeypatch.setattr(sinkhorn, "_iterate", recording_iterate)
    grouped = value_and_gradients(("online", {}), x, y, eps=1e-3, n_iters=20, **options)
    assert solved == [2, 2, 1]
    for a, b in zip(grouped, whole):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-16)


class LargestTensor(TorchDispatchMode):
    """Records the largest number of elements of any tensor an aten op creates while active."""

    def __init__(self) -> None:
        super().__init__()
        self.largest = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        for tensor in out if isinstance(out, (tuple, list)) else (out,):
            if isinstance(tensor, torch.Tensor):
                self.largest = max(self.largest, tensor.numel())
        return out


def saved_and_largest(backend: str, n_iters: int, track_largest: bool = True, **options) -> tuple[int, int]:
    """Bytes of the tensors autograd saves for backward (counted by storage, so views of one tensor count once)
    and, with ``track_largest`` (eager code only), the largest tensor created in forward and backward; B = 2,
    m = 60, n = 50, D = 3."""
    x, y = road_like_clouds(2, 50, seed=5, extra=10)
    x, y = y.requires_grad_(True), x.requires_grad_(True)
    storages: dict[int, int] = {}

    def pack(tensor: torch.Tensor) -> torch.Tensor:
        storage = tensor.untyped_storage()
        storages[storage.data_ptr()] = storage.nbytes()
        return tensor

    mode = LargestTensor()
    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        if track_largest:
            with mode:
                sinkhorn_cost(x, y, eps=1e-3, n_iters=n_iters, backend=backend, **options).sum().backward()
        else:
            sinkhorn_cost(x, y, eps=1e-3, n_iters=n_iters, backend=backend, **options).sum().backward()
    return sum(storages.values()), mode.largest


def test_online_memory_does_not_grow_with_iterations() -> None:
    """Deterministic memory accounting (no allocator or RSS noise): the peak is at most what autograd saves plus a
    few of the largest temporaries. For the eager online backend (blocks of 8 points) both are independent of the
    iteration count (3 vs 40 iterations): autograd saves the final potentials and the row moments,
    O(B (m + n) D), and no tensor is larger than a transposed copy of a cloud (B D m = 360 elements) or the three
    reused block buffers of the moments (3 B 8 8 = 384), let alone B m n = 6000. The same counters see the unrolled
    backend's saved tensors grow by at least the potential and the log-sum-exp of each half-iteration,
    2 B (m + n) float64 values per iteration, so they do detect growth."""
    saved_short, largest_short = saved_and_largest("online", 3, fuse=False, tile=8)
    saved_long, largest_long = saved_and_largest("online", 40, fuse=False, tile=8)
    assert saved_long == saved_short <= 8 * 2 * (60 + 50) * 3 * 3
    assert largest_long == largest_short <= max(2 * 3 * 60, 3 * 2 * 8 * 8)
    unrolled_short, _ = saved_and_largest("unrolled", 3)
    unrolled_long, _ = saved_and_largest("unrolled", 40)
    assert unrolled_long - unrolled_short >= (40 - 3) * 2 * 2 * (60 + 50) * 8


def test_fused_online_saves_as_little_as_eager() -> None:
    """The compiled kernels run inside the iteration and never reach autograd: the fused online backend saves the
    same bytes for backward as the eager one, and the same for 3 and 40 iterations."""
    eager, _ = saved_and_largest("online", 3, fuse=False)
    assert saved_and_largest("online", 3, track_largest=False, fuse=True)[0] == eager
    assert saved_and_largest("online", 40, track_largest=False, fuse=True)[0] == eager


def exact_ot(x: torch.Tensor, y: torch.Tensor) -> float:
    """POT's network simplex (ot.emd2): the exact OT cost of one pair with uniform weights."""
    m, n = x.shape[1], y.shape[1]
    return ot.emd2(np.full(m, 1 / m), np.full(n, 1 / n), squared_distances(x, y)[0].numpy(), numItermax=10**7)


@pytest.mark.parametrize("frame", [5, 20])
def test_annealing_reaches_exact_ot_where_the_paper_setting_does_not(frame: int) -> None:
    """On a street pair the paper's fixed eps = 1e-3 with 100 iterations stays > 10 % below the exact OT cost
    (its marginals are not yet satisfied, so <P, C> can undercut OT), while symmetric eps-scaling with the same
    100 iterations lands within 2.5 % of it."""
    x, y = street_pair(frame)
    exact = exact_ot(x, y)
    fixed = sinkhorn_cost(x, y, eps=1e-3, n_iters=100, backend="envelope").item() / exact
    annealed = sinkhorn_cost(x, y, eps=1e-3, n_iters=100, backend="envelope", anneal=True).item() / exact
    assert fixed < 0.9
    assert abs(annealed - 1) < 0.025


def test_annealing_with_alternating_updates_would_diverge() -> None:
    """Why the annealed updates are symmetric: the same schedule (100 eps values from the squared diameter down to
    1e-3, potentials in cost units carried across eps changes) with Gauss-Seidel updates (f from the old g, then g
    from the new f), written out here, ends at more than twice the exact cost on the street pair, while the
    symmetric schedule is within 2.5 % (previous test)."""
    x, y = street_pair(5)
    cost = squared_distances(x, y)[0]
    log_w = math.log(1 / 832)
    points = torch.cat([x, y], dim=1)[0]
    start = float((points.amax(0) - points.amin(0)).square().sum())
    schedule = [start * (1e-3 / start) ** (k / 98) for k in range(99)] + [1e-3]
    f_cost = torch.zeros(832, dtype=torch.float64)
    g_cost = torch.zeros(832, dtype=torch.float64)
    for e in schedule:
        f_cost = -e * torch.logsumexp(log_w + (g_cost[None, :] - cost) / e, dim=1)
        g_cost = -e * torch.logsumexp(log_w + (f_cost[:, None] - cost) / e, dim=0)
    plan = torch.exp(2 * log_w + (f_cost[:, None] + g_cost[None, :] - cost) / 1e-3)
    assert float((plan * cost).sum()) / exact_ot(x, y) > 2.0


def test_tolerance_stops_early_with_the_fixed_iteration_result() -> None:
    """At eps = 0.05 on unit-cube clouds the iteration converges geometrically. With tol = 1e-9 it stops at some
    k < 500 with a marginal error below tol, and the value equals running exactly k iterations without tol
    (the check only reads the potentials). The error is |P 1 - 1/m|_1 of the returned plan's predecessor, so the
    returned plan (one more half-update) has row sums within tol of 1/m and exact column sums. An unreachable
    tol runs all iterations."""
    generator = torch.Generator().manual_seed(6)
    x = torch.rand(2, 12, 3, generator=generator, dtype=torch.float64)
    y = torch.rand(2, 9, 3, generator=generator, dtype=torch.float64)
    result = sinkhorn_potentials(x, y, 0.05, 500, tol=1e-9)
    assert result.iterations < 500 and (result.error < 1e-9).all()
    plain = sinkhorn_cost(x, y, 0.05, result.iterations)
    torch.testing.assert_close(sinkhorn_cost(x, y, 0.05, 500, tol=1e-9), plain, rtol=1e-14, atol=0.0)
    plan = sinkhorn_plan(x, y, 0.05, 500, tol=1e-9)
    assert (plan.sum(2) - 1 / 12).abs().sum(1).max() < 1e-9
    torch.testing.assert_close(plan.sum(1), torch.full((2, 9), 1 / 9, dtype=torch.float64), rtol=1e-12, atol=0.0)
    assert sinkhorn_potentials(x, y, 0.05, 30, tol=1e-30).iterations == 30
    annealed = sinkhorn_potentials(x, y, 0.05, 500, anneal=True, anneal_iters=20, tol=1e-9)
    assert 20 < annealed.iterations < 500 and (annealed.error < 1e-9).all()


def unbalanced_reference(x: torch.Tensor, y: torch.Tensor, eps: float, tau: float, n_iters: int) -> torch.Tensor:
    """Plain multiplicative unbalanced Sinkhorn (Chizat et al.; GeomLoss' convention), one pair, float64:
    minimise <P, C> + eps KL(P | a b^T) + tau KL(P 1 | a) + tau KL(P^T 1 | b); with P = a_i b_j exp((F_i + G_j -
    C_ij) / eps) the updates are F = -kappa eps log(K (b exp(G / eps))), kappa = tau / (tau + eps), K = exp(-C/eps),
    starting from G = -eps log(1/n) (the paper's v = 1); returns the plan."""
    m, n = len(x), len(y)
    a, b = torch.full((m,), 1 / m, dtype=torch.float64), torch.full((n,), 1 / n, dtype=torch.float64)
    K = torch.exp(-((x[:, None] - y[None]) ** 2).sum(-1) / eps)
    kappa = tau / (tau + eps)
    G = -eps * torch.log(b) * torch.ones(n, dtype=torch.float64)
    for _ in range(n_iters):
        F = -kappa * eps * torch.log(K @ (b * torch.exp(G / eps)))
        G = -kappa * eps * torch.log(K.T @ (a * torch.exp(F / eps)))
    return a[:, None] * b[None] * torch.exp((F[:, None] + G[None]) / eps) * K


def test_unbalanced_matches_plain_unbalanced_sinkhorn() -> None:
    """At eps = 0.5, where K does not underflow, the log-domain unbalanced iteration (tau = 0.2) reproduces the
    plain multiplicative one written out above to 1e-10: plan and value, m != n, 40 iterations."""
    generator = torch.Generator().manual_seed(7)
    x = torch.rand(1, 7, 3, generator=generator, dtype=torch.float64)
    y = torch.rand(1, 5, 3, generator=generator, dtype=torch.float64)
    expected = unbalanced_reference(x[0], y[0], 0.5, 0.2, 40)
    torch.testing.assert_close(sinkhorn_plan(x, y, 0.5, 40, tau=0.2)[0], expected, rtol=1e-10, atol=0.0)
    value = (expected * squared_distances(x, y)[0]).sum()
    torch.testing.assert_close(sinkhorn_cost(x, y, 0.5, 40, tau=0.2, backend="online")[0], value, rtol=1e-10, atol=0.0)


def test_unbalanced_leaves_extra_points_unmatched() -> None:
    """x: 27 lattice points 1 m apart; y: the same points with 5 cm noise plus 5 extra points >= 9 m away.
    Balanced, each extra point must receive its 1/32 of the mass from >= 9 m away: <P, C> >= 5/32 x 81 ~ 12.
    Unbalanced (tau = 0.5 m^2), the g update makes the mass a column receives b_j exp(-G_j / tau), with the dual
    potential G_j ~ the cost of reaching y_j: >= 81 m^2 for an extra point (mass < b_j e^-160), <= ~0.02 m^2 for a
    noisy copy (C ~ 0.0075: mass > 0.96 b_j). What is transported is then the near pairs' cost, < 0.01."""
    generator = torch.Generator().manual_seed(8)
    points = lattice(1.0)
    near = points + 0.05 * torch.randn(points.shape, generator=generator, dtype=torch.float64)
    extra = torch.tensor(
        [[12.0, 0.0, 0.0], [0.0, 12.0, 0.0], [0.0, 0.0, 12.0], [12.0, 12.0, 0.0], [-10, 1, 1]], dtype=torch.float64
    )
    x, y = points[None], torch.cat([near, extra])[None]
    balanced = sinkhorn_cost(x, y, eps=1e-3, n_iters=100)
    assert balanced.item() > 12.0
    plan = sinkhorn_plan(x, y, eps=1e-3, n_iters=100, tau=0.5)
    received = plan.sum(1)[0]
    assert received[27:].max() < 1e-12
    assert (received[:27] > 0.96 / 32).all()
    for backend in ("unrolled", "online"):
        assert sinkhorn_cost(x, y, eps=1e-3, n_iters=100, tau=0.5, backend=backend).item() < 0.01


@pytest.mark.parametrize("engine", ENGINES, ids=engine_id)
def test_masked_points_are_dropped(engine: tuple[str, dict]) -> None:
    """Masking is the same as deleting the points: values and gradients equal those of the clouds without them
    (uniform weights over the remaining points), masked points get no gradient, and an item whose mask keeps no
    point on one side costs 0."""
    x, y = road_like_clouds(2, 20, seed=9, extra=3)
    generator = torch.Generator().manual_seed(10)
    x_mask = torch.rand(2, 20, generator=generator) > 0.4
    y_mask = torch.rand(2, 23, generator=generator) > 0.4
    value, gx, gy = value_and_gradients(engine, x, y, eps=1e-3, n_iters=30, x_mask=x_mask, y_mask=y_mask)
    for b in range(2):
        v, ex, ey = value_and_gradients(engine, x[b : b + 1, x_mask[b]], y[b : b + 1, y_mask[b]], eps=1e-3, n_iters=30)
        torch.testing.assert_close(value[b], v[0], rtol=1e-10, atol=0.0)
        torch.testing.assert_close(gx[b, x_mask[b]], ex[0], rtol=1e-9, atol=1e-14)
        torch.testing.assert_close(gy[b, y_mask[b]], ey[0], rtol=1e-9, atol=1e-14)
        assert gx[b, ~x_mask[b]].abs().max() < 1e-200 and gy[b, ~y_mask[b]].abs().max() < 1e-200
    x_mask[1] = False
    value, gx, _ = value_and_gradients(engine, x, y, eps=1e-3, n_iters=30, x_mask=x_mask, y_mask=y_mask)
    assert value[1] == 0.0 and value[0] > 0.0 and gx[1].abs().max() == 0.0


def test_missing_compiler_falls_back_to_eager_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    """When torch.compile cannot build the kernels, fusion is reported unavailable once, with a warning naming
    the reason, and the online backend computes the same value with eager blocks."""

    def broken(name: str):
        def kernel(*args):
            raise RuntimeError("no C++ compiler")

        return kernel

    monkeypatch.setattr(online, "_FUSION_WORKS", {})
    monkeypatch.setattr(online, "_compiled", broken)
    x, y = road_like_clouds(1, 10, seed=11)
    with pytest.warns(RuntimeWarning, match="no C\\+\\+ compiler"):
        value = sinkhorn_cost(x, y, n_iters=10, backend="online")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sinkhorn_cost(x, y, n_iters=10, backend="online")
    torch.testing.assert_close(value, sinkhorn_cost(x, y, n_iters=10), rtol=1e-10, atol=0.0)


def test_keops_missing_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without pykeops (simulated by hiding the module) backend "keops" raises an ImportError that names the
    install command."""
    monkeypatch.setitem(sys.modules, "pykeops", None)
    monkeypatch.setitem(sys.modules, "pykeops.torch", None)
    assert not keops_available()
    x = torch.rand(1, 4, 3)
    with pytest.raises(ImportError, match="backend 'keops' needs .*pip install pykeops"):
        sinkhorn_cost(x, x, backend="keops")


def test_bad_options_are_reported() -> None:
    x = torch.rand(1, 4, 3)
    with pytest.raises(ValueError, match="backend must be one of unrolled, envelope, online, keops, got 'sparse'"):
        sinkhorn_cost(x, x, backend="sparse")
    with pytest.raises(ValueError, match="grad='envelope' contradicts backend='unrolled'"):
        sinkhorn_cost(x, x, grad="envelope", backend="unrolled")
    with pytest.raises(ValueError, match="tol must be positive"):
        sinkhorn_cost(x, x, tol=0.0)
    with pytest.raises(ValueError, match="tau must be positive"):
        sinkhorn_cost(x, x, tau=-1.0)
    with pytest.raises(ValueError, match="anneal_iters needs anneal=True"):
        sinkhorn_cost(x, x, anneal_iters=10)
    with pytest.raises(ValueError, match=r"anneal_iters needs .* <= n_iters - 1 = 9"):
        sinkhorn_cost(x, x, n_iters=10, anneal=True, anneal_iters=10)
    with pytest.raises(ValueError, match="anneal needs n_iters >= 2"):
        sinkhorn_cost(x, x, n_iters=1, anneal=True)
    with pytest.raises(ValueError, match="tile must be a positive"):
        sinkhorn_cost(x, x, backend="online", tile=0)
    with pytest.raises(ValueError, match=r"x_mask must be a bool tensor of shape \(1, 4\)"):
        sinkhorn_cost(x, x, x_mask=torch.ones(1, 4))
    with pytest.raises(ValueError, match=r"y_mask must be a bool tensor of shape \(1, 4\)"):
        sinkhorn_cost(x, x, y_mask=torch.ones(1, 5, dtype=torch.bool))
