"""Tests of kernel truncation (``plgin_train.ot.truncation``): the k-d ordering and cluster bookkeeping, the
box bound against every cost, and the truncated online backend against the full online backend (same values
and gradients to rounding, under every option), with blocks actually skipped, the dense fallback, and the
warm-started shift redone where it is wrong."""

from __future__ import annotations

import math

import pytest
import torch

from plgin_train.ot import sinkhorn_cost, squared_distances, truncation
from plgin_train.ot.truncation import Clusters, TruncatedReductions, box_distances, kd_order
from tests.ot.test_sinkhorn_backends import road_like_clouds, street_pair

pytestmark = pytest.mark.usefixtures("one_thread")


class _Streamed:
    """Stand-in for the dense fallback that must not be used."""

    def row_lse(self, h, inv_eps):
        raise AssertionError("the dense fallback ran")

    col_lse = row_lse


def slab_clouds(batch: int, points: int, seed: int, extra: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """float64 clouds spread like a street slab: uniform in 30 x 2 x 40 m (nearest neighbours ~1.5 m apart, so at
    eps = 1e-3 a point only sees its neighbourhood: under a third of the 8-point cluster pairs are active); y is x
    with 10 cm Gaussian noise, moved by (0.1, 0, 0.3) m, with ``extra`` more points."""
    generator = torch.Generator().manual_seed(seed)
    size = torch.tensor([30.0, 2.0, 40.0], dtype=torch.float64)
    x = torch.rand(batch, points + extra, 3, generator=generator, dtype=torch.float64) * size
    noise = 0.1 * torch.randn(batch, points + extra, 3, generator=generator, dtype=torch.float64)
    y = x + noise + torch.tensor([0.1, 0.0, 0.3], dtype=torch.float64)
    return x[:, :points].contiguous(), y


def full_lse(x: torch.Tensor, y: torch.Tensor, h: torch.Tensor, inv_eps: float) -> torch.Tensor:
    """(B, m) ``logsumexp_j(h_j - C_ij inv_eps)`` from the materialised cost (the independent reference)."""
    return torch.logsumexp(h.unsqueeze(1) - squared_distances(x, y) * inv_eps, dim=2)


def test_kd_order_is_a_permutation_whose_clusters_do_not_straddle_separate_groups() -> None:
    """Two groups of 24 points 100 m apart, interleaved at random: with clusters of 8 every cluster holds points of
    one group only; and for sizes that are not multiples of the cluster, every order is a permutation."""
    generator = torch.Generator().manual_seed(0)
    near = torch.rand(3, 24, 3, generator=generator, dtype=torch.float64)
    far = near + torch.tensor([100.0, 0.0, 0.0], dtype=torch.float64)
    points = torch.cat([near, far], dim=1)
    shuffle = torch.stack([torch.randperm(48, generator=generator) for _ in range(3)])
    points = points.gather(1, shuffle.unsqueeze(2).expand(-1, -1, 3))
    order = kd_order(points, 8)
    group = (points[..., 0] > 50).gather(1, order).view(3, 6, 8)
    assert bool((group.all(dim=2) | (~group).all(dim=2)).all())
    for size, cluster in ((47, 8), (5, 8), (100, 7)):
        order = kd_order(torch.rand(2, size, 3, generator=generator), cluster)
        assert torch.equal(order.sort(dim=1).values, torch.arange(size).expand(2, size))


def test_clusters_gather_and_scatter_round_trip() -> None:
    """``gather`` puts per-point values in cluster order (``-inf`` padding), ``scatter`` undoes it, also for
    values with a middle dimension (the moments), and the boxes hold their clusters' points."""
    generator = torch.Generator().manual_seed(1)
    points = torch.rand(2, 29, 3, generator=generator)
    clusters = Clusters(points, 8)
    values = torch.rand(2, 29, generator=generator)
    tiles = clusters.gather(values)
    assert tiles.shape == (8, 8) and torch.isinf(tiles.view(2, 32)[:, 29:]).all()
    torch.testing.assert_close(clusters.scatter(tiles), values, rtol=0, atol=0)
    moments = torch.rand(2, 29, 3, generator=generator)
    per_cluster = torch.stack([clusters.gather(moments[..., k]) for k in range(3)], dim=2)  # (B T, t, 3)
    torch.testing.assert_close(clusters.scatter(per_cluster), moments, rtol=0, atol=0)
    coords = clusters.coords.view(2, 4, 3, 8)
    assert bool((coords >= clusters.low.unsqueeze(3)).all() and (coords <= clusters.high.unsqueeze(3)).all())


def test_box_distances_bound_every_cost_between_two_clusters() -> None:
    """Each entry is at most the smallest computed cost between the two clusters' points (so no skipped term is
    underestimated), and within the slack of it when the nearest pair spans the boxes' gap along one axis."""
    x, y = road_like_clouds(2, 60, seed=3, extra=9)
    x, y = x.float(), y.float()
    rows, cols = Clusters(x, 8), Clusters(y, 8)
    bound = box_distances(rows, cols)
    cost = squared_distances(
        rows.coords.view(2, 8, 3, 8).transpose(2, 3).reshape(2, 64, 3),
        cols.coords.view(2, 9, 3, 8).transpose(2, 3).reshape(2, 72, 3),
    )
    smallest = cost.view(2, 8, 8, 9, 8).amin(dim=(2, 4))
    assert bool((bound <= smallest).all())
    assert bool((bound > 0).any()) and bool((bound == 0).any())
    # Two single-point clusters: the bound is their distance, shrunk by the slack only.
    a = Clusters(torch.tensor([[[0.0, 0.0, 0.0]]]), 1)
    b = Clusters(torch.tensor([[[3.0, 4.0, 0.0]]]), 1)
    torch.testing.assert_close(box_distances(a, b), torch.tensor([[[25.0 * (1 - truncation.BOUND_SLACK)]]]))


OPTION_SETS = {
    "paper": {},
    "anneal": {"anneal": True, "anneal_iters": 20},
    "unbalanced": {"tau": 0.05},
    "masked": {"masked": True},
    "tol": {"tol": 1e-3, "n_iters": 200},
}


def value_and_gradients(x, y, **options):
    x = x.clone().requires_grad_(True)
    y = y.clone().requires_grad_(True)
    value = sinkhorn_cost(x, y, backend="online", **options)
    grad_x, grad_y = torch.autograd.grad(value.sum(), (x, y))
    return value.detach(), grad_x, grad_y


@pytest.mark.parametrize("fuse", [True, False])
@pytest.mark.parametrize("options", OPTION_SETS.values(), ids=OPTION_SETS.keys())
def test_truncated_online_equals_full_online(options: dict, fuse: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """float64, clusters of 8 (23-26 per cloud): the truncated backend returns the full online backend's value and
    envelope gradients to 1e-10 relative under every option, fused or eager (the skipped terms are below e^-40 of
    their rows' largest), having skipped blocks."""
    monkeypatch.setattr(truncation, "MIN_CLUSTER", 8)
    instances = []
    original = TruncatedReductions.__init__

    def recording_init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        instances.append(self)

    monkeypatch.setattr(TruncatedReductions, "__init__", recording_init)
    x, y = slab_clouds(2, 180, seed=6, extra=21)
    options = dict(options)
    if options.pop("masked", False):
        generator = torch.Generator().manual_seed(7)
        options["x_mask"] = torch.rand(2, 180, generator=generator) > 0.3
        options["y_mask"] = torch.rand(2, 201, generator=generator) > 0.3
    options.setdefault("n_iters", 30)
    full = value_and_gradients(x, y, eps=1e-3, fuse=fuse, truncate=False, **options)
    truncated = value_and_gradients(x, y, eps=1e-3, fuse=fuse, truncate=True, **options)
    assert bool((full[0] > 0).all())
    for a, b in zip(truncated, full):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12 * float(b.abs().max()))
    assert len(instances) == 1 and instances[0].pairs < instances[0].total


def test_truncation_skips_most_blocks_and_matches_the_materialised_reference() -> None:
    """On the slab clouds at eps = 1e-3, clusters of 8: 30 iterations reduce under half of the block pairs, never
    call the dense fallback, and each log-sum-exp equals ``torch.logsumexp`` over the materialised cost."""
    x, y = slab_clouds(2, 180, seed=6, extra=21)
    reductions = TruncatedReductions(x, y, _Streamed(), fused=True, cluster=8)
    log_a = torch.full((2, 180), -math.log(180), dtype=x.dtype)
    log_b = torch.full((2, 201), -math.log(201), dtype=x.dtype)
    g = torch.zeros(2, 201, dtype=x.dtype)
    for _ in range(30):
        f = log_a - reductions.row_lse(log_b + g, 1e3)
        h = log_a + f
        g = log_b - reductions.col_lse(h, 1e3)
        torch.testing.assert_close(log_b - g, full_lse(y, x, h, 1e3), rtol=1e-12, atol=1e-9)
    assert reductions.pairs < 0.5 * reductions.total


def test_most_blocks_active_uses_the_dense_fallback() -> None:
    """At a large eps every block matters: the truncated reductions hand over to the dense streamed ones, with the
    same result."""
    x, y = road_like_clouds(1, 64, seed=8)
    calls = []

    class Recording:
        def row_lse(self, h, inv_eps):
            calls.append("row")
            return full_lse(x, y, h, inv_eps)

    reductions = TruncatedReductions(x, y, Recording(), fused=True, cluster=8)
    h = torch.zeros(1, 64, dtype=x.dtype)
    torch.testing.assert_close(reductions.row_lse(h, 1e-2), full_lse(x, y, h, 1e-2))
    assert calls == ["row"] and reductions.pairs == reductions.total


def test_a_wrong_warm_shift_is_redone_with_the_exact_maximum() -> None:
    """The second reduction starts from the first one's log-sum-exp as its shift; with potentials changed by
    hundreds of nats that shift overflows or underflows some rows, which are redone: the result still equals the
    materialised reference, and the exact-maximum pass ran."""
    x, y = slab_clouds(1, 120, seed=9, extra=8)
    x, y = x.float(), y.float()
    reductions = TruncatedReductions(x, y, _Streamed(), fused=True, cluster=8)
    generator = torch.Generator().manual_seed(10)
    h = torch.zeros(1, 128)
    torch.testing.assert_close(reductions.row_lse(h, 1e3), full_lse(x, y, h, 1e3), rtol=1e-6, atol=1e-3)
    kernels = []
    original = reductions._reduce

    def spy(kernel, *args):
        kernels.append(kernel)
        return original(kernel, *args)

    reductions._reduce = spy
    h = 300.0 * torch.randn(1, 128, generator=generator)
    expected = full_lse(x.double(), y.double(), h.double(), 1e3).float()
    torch.testing.assert_close(reductions.row_lse(h, 1e3), expected, rtol=1e-6, atol=1e-2)
    # The lower bounds' block maxima, the warm-started sums, then the exact maxima and sums of the redone rows.
    assert kernels == ["max", "sumexp", "max", "sumexp"]


def test_street_pair_default_clusters_float32() -> None:
    """The paper's setting on a street pair (832 points, float32, eps 1e-3, 100 iterations, default clusters of
    32): the truncated value and gradients equal the full online backend's to float32 rounding (1e-5)."""
    x, y = street_pair(5)
    x, y = x.float(), y.float()
    full = value_and_gradients(x, y, truncate=False)
    truncated = value_and_gradients(x, y, truncate=True)
    for a, b in zip(truncated, full):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5 * float(b.abs().max()))


def test_truncate_is_an_online_option_only() -> None:
    x, y = road_like_clouds(1, 10, seed=11)
    for backend in ("unrolled", "envelope", "keops"):
        with pytest.raises(ValueError, match="truncate applies to backend 'online' only"):
            sinkhorn_cost(x, y, backend=backend, truncate=True)
