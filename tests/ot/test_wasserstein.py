"""Tests of the Sinkhorn solver against POT, a plain write-up of Algorithm 1, exact OT and finite differences."""

from __future__ import annotations

import math

import numpy as np
import ot
import pytest
import torch

from plgin_train.ot import sinkhorn_cost, sinkhorn_plan, squared_distances

#: One intra-op thread for the (B, m, n) reductions (``tests/losses/conftest.py``).
pytestmark = pytest.mark.usefixtures("one_thread")


def lattice(spacing: float) -> torch.Tensor:
    """(27, 3) float64 points of a 3x3x3 lattice with the given spacing."""
    axis = torch.arange(3, dtype=torch.float64) * spacing
    return torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), dim=-1).reshape(-1, 3)


def road_like_clouds(batch: int, points: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Back-projected-looking clouds: rays in a 90 degree cone at depths 5-80 m; y is x plus 5 cm noise."""
    rays = torch.cat([torch.rand(batch, points, 2, generator=generator) * 2 - 1, torch.ones(batch, points, 1)], -1)
    depth = 5.0 + 75.0 * torch.rand(batch, points, 1, generator=generator)
    x = (rays * depth).double()
    y = x + 0.05 * torch.randn(x.shape, generator=generator, dtype=torch.float64)
    return x, y


def algorithm1_log_domain(x: torch.Tensor, y: torch.Tensor, eps: float, n_iters: int) -> torch.Tensor:
    """The paper's Algorithm 1 for one pair, float64, in the log domain, written out line by line.

    log u = log(1/m) - log(G v), log v = log(1/n) - log(G^T u) with log(G v)_i = logsumexp_j(-C_ij/eps + log v_j);
    v = 1 initially; u first, then v; return sum_ij u_i G_ij v_j C_ij.
    """
    x, y = x.double(), y.double()
    m, n = x.shape[0], y.shape[0]
    C = torch.stack([torch.stack([((x[i] - y[j]) ** 2).sum() for j in range(n)]) for i in range(m)])
    log_G = -C / eps
    log_v = torch.zeros(n, dtype=torch.float64)
    log_u = torch.zeros(m, dtype=torch.float64)
    for _ in range(n_iters):
        log_u = math.log(1.0 / m) - torch.logsumexp(log_G + log_v[None, :], dim=1)
        log_v = math.log(1.0 / n) - torch.logsumexp(log_G + log_u[:, None], dim=0)
    P = torch.exp(log_u[:, None] + log_G + log_v[None, :])
    return (P * C).sum()


def algorithm1_multiplicative(x: torch.Tensor, y: torch.Tensor, eps: float, n_iters: int) -> float:
    """Algorithm 1 literally (G = exp(-C/eps), no logs), float64; only usable where G does not underflow."""
    x, y = x.double(), y.double()
    m, n = x.shape[0], y.shape[0]
    C = ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1)
    G = torch.exp(-C / eps)
    v = torch.ones(n, dtype=torch.float64)
    u = torch.ones(m, dtype=torch.float64)
    for _ in range(n_iters):
        u = (1.0 / m) / (G @ v)
        v = (1.0 / n) / (G.T @ u)
    return float(((u[:, None] * G * v[None, :]) * C).sum())


def regularised_value(x: torch.Tensor, y: torch.Tensor, eps: float, n_iters: int) -> torch.Tensor:
    """<P, C> - eps H(P) with H(P) = -sum P (log P - 1), from the (converged) plan; (B,)."""
    plan = sinkhorn_plan(x, y, eps, n_iters)
    cost = squared_distances(x, y)
    return (plan * cost).sum((1, 2)) + eps * (plan * (torch.log(plan) - 1.0)).sum((1, 2))


def test_matches_pot_when_converged() -> None:
    """POT's sinkhorn2 (log-domain solver, cost ot.dist = squared euclidean) returns <P, C> without the entropy,
    like the paper. At eps = 0.05 on unit-cube clouds both have converged (here the value changes by less than
    1e-14 between 200 and 2,000 iterations; 500 are run), so the two independent solvers must agree to 1e-4
    relative (float64 and float32), also for m != n."""
    generator = torch.Generator().manual_seed(0)
    x = torch.rand(3, 30, 3, generator=generator, dtype=torch.float64)
    y = torch.rand(3, 40, 3, generator=generator, dtype=torch.float64)
    expected = [
        ot.sinkhorn2(
            np.full(30, 1 / 30),
            np.full(40, 1 / 40),
            ot.dist(x[b].numpy(), y[b].numpy()),
            0.05,
            method="sinkhorn_log",
            numItermax=5000,
            stopThr=1e-12,
        )
        for b in range(3)
    ]
    expected = torch.tensor(np.array(expected, dtype=np.float64))
    for dtype in (torch.float64, torch.float32):
        value = sinkhorn_cost(x.to(dtype), y.to(dtype), eps=0.05, n_iters=500)
        assert value.dtype == dtype and value.shape == (3,)
        torch.testing.assert_close(value.double(), expected, rtol=1e-4, atol=0.0)


def test_paper_setting_matches_plain_algorithm1() -> None:
    """At the paper's eps = 1e-3 and 100 iterations (unconverged on these clouds, so the result depends on the
    initialisation v = 1 and on updating u before v), the batched solver reproduces the plain float64 write-up
    of Algorithm 1 item by item to 1e-9 relative in float64. In float32 the mass sits on near pairs
    (~9 cm apart, C / eps ~ 10, so the potentials are O(10) and their rounding is negligible); rounding the
    inputs (ulp <= 7.6e-6 m at 80 m) changes each such squared distance by at most ~2e-4 relative with random
    sign, so the float32 value is checked to 1e-4."""
    generator = torch.Generator().manual_seed(1)
    x, y = road_like_clouds(2, 60, generator)
    expected = torch.stack([algorithm1_log_domain(x[b], y[b], 1e-3, 100) for b in range(2)])
    torch.testing.assert_close(sinkhorn_cost(x, y, eps=1e-3, n_iters=100), expected, rtol=1e-9, atol=0.0)
    float32_value = sinkhorn_cost(x.float(), y.float(), eps=1e-3, n_iters=100).double()
    torch.testing.assert_close(float32_value, expected, rtol=1e-4, atol=0.0)


def test_paper_setting_gradient_matches_autograd_through_plain_algorithm1() -> None:
    """grad="unrolled" recomputes the log-sum-exp arguments in backward instead of storing them; its gradient
    must equal plain autograd through the written-out Algorithm 1 (eps = 1e-3, 100 iterations, float64)."""
    generator = torch.Generator().manual_seed(11)
    x, y = road_like_clouds(1, 25, generator)
    x.requires_grad_(True)
    y.requires_grad_(True)
    expected = torch.autograd.grad(algorithm1_log_domain(x[0], y[0], 1e-3, 100), (x, y))
    actual = torch.autograd.grad(sinkhorn_cost(x, y, eps=1e-3, n_iters=100).sum(), (x, y))
    for a, e in zip(actual, expected):
        torch.testing.assert_close(a, e, rtol=1e-8, atol=1e-12)


def test_update_order_matches_multiplicative_algorithm1() -> None:
    """With eps large enough that G = exp(-C/eps) does not underflow, the literal multiplicative Algorithm 1
    after only 3 iterations (far from converged, so the order and initialisation matter) is reproduced."""
    generator = torch.Generator().manual_seed(2)
    x = torch.rand(1, 7, 3, generator=generator, dtype=torch.float64)
    y = torch.rand(1, 5, 3, generator=generator, dtype=torch.float64)
    for n_iters in (1, 3):
        expected = algorithm1_multiplicative(x[0], y[0], 0.02, n_iters)
        assert sinkhorn_cost(x, y, eps=0.02, n_iters=n_iters).item() == pytest.approx(expected, rel=1e-10)


def test_one_point_against_many_is_the_mean_squared_distance() -> None:
    """m = 1: the constraints force P_1j = 1/n, reached by the first v update, so W = mean_j |x - y_j|^2
    for any eps and any number of iterations (m != n)."""
    x = torch.tensor([[[1.0, 2.0, 3.0]]], dtype=torch.float64)
    y = torch.tensor([[[1.0, 2.0, 4.0], [0.0, 2.0, 3.0], [1.0, 0.0, 3.0], [3.0, 2.0, 3.0]]], dtype=torch.float64)
    expected = (1.0 + 1.0 + 4.0 + 4.0) / 4
    for eps in (1e-3, 1.0):
        assert sinkhorn_cost(x, y, eps=eps, n_iters=1).item() == pytest.approx(expected, rel=1e-12)
        assert sinkhorn_cost(y, x, eps=eps, n_iters=5).item() == pytest.approx(expected, rel=1e-12)


def test_approaches_exact_ot_as_eps_shrinks() -> None:
    """y is a 0.3 m lattice x with 5 cm noise; POT's exact solver (ot.emd2) gives W^2. The entropic value's
    error must decrease with eps in {0.1, 0.01, 0.001} and be below 1e-6 relative at 1e-3: the next-best
    assignment costs ~0.3^2 = 0.09 more per point, so exp(-0.09 / 1e-3) leaves no mass off the optimal plan."""
    generator = torch.Generator().manual_seed(3)
    points = lattice(0.3)
    x = points[None]
    y = (points + 0.05 * torch.randn(points.shape, generator=generator, dtype=torch.float64))[None]
    weights = np.full(27, 1 / 27)
    exact = ot.emd2(weights, weights, ot.dist(x[0].numpy(), y[0].numpy()))
    errors = [abs(sinkhorn_cost(x, y, eps=eps, n_iters=1000).item() - exact) / exact for eps in (0.1, 0.01, 0.001)]
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-6


def test_symmetric_when_converged() -> None:
    """W(X, Y) = W(Y, X) for the converged entropic plan (the plan of the swapped problem is P^T)."""
    generator = torch.Generator().manual_seed(4)
    x = torch.rand(2, 12, 3, generator=generator, dtype=torch.float64)
    y = torch.rand(2, 9, 3, generator=generator, dtype=torch.float64)
    torch.testing.assert_close(
        sinkhorn_cost(x, y, eps=0.05, n_iters=500), sinkhorn_cost(y, x, eps=0.05, n_iters=500), rtol=1e-9, atol=0.0
    )


def test_plan_marginals() -> None:
    """After the final v update the column sums are exactly 1/n; at convergence the row sums are 1/m."""
    generator = torch.Generator().manual_seed(5)
    x = torch.rand(2, 8, 3, generator=generator, dtype=torch.float64)
    y = torch.rand(2, 11, 3, generator=generator, dtype=torch.float64)
    short = sinkhorn_plan(x, y, eps=0.01, n_iters=3)
    torch.testing.assert_close(short.sum(1), torch.full((2, 11), 1 / 11, dtype=torch.float64), rtol=1e-12, atol=0.0)
    converged = sinkhorn_plan(x, y, eps=0.05, n_iters=500)
    torch.testing.assert_close(converged.sum(2), torch.full((2, 8), 1 / 8, dtype=torch.float64), rtol=1e-9, atol=0.0)


@pytest.mark.parametrize("grad", ["unrolled", "envelope"])
def test_finite_on_hard_float32_inputs(grad: str) -> None:
    """eps = 1e-3, 100 iterations, float32, coordinates up to 80 m, duplicate points, and a cloud whose
    points all have the same depth: the value is finite and non-negative, gradients are finite."""
    generator = torch.Generator().manual_seed(6)
    x, y = road_like_clouds(3, 200, generator)
    x, y = x.float(), y.float()
    x[:, 1] = x[:, 0]
    y[:, 2] = y[:, 3]
    x[2, :, 2] = 80.0
    y[2, :, 2] = 80.0
    x.requires_grad_(True)
    y.requires_grad_(True)
    value = sinkhorn_cost(x, y, eps=1e-3, n_iters=100, grad=grad)
    assert torch.isfinite(value).all() and (value >= 0).all()
    value.sum().backward()
    assert torch.isfinite(x.grad).all() and torch.isfinite(y.grad).all()
    assert x.grad.abs().sum() > 0 and y.grad.abs().sum() > 0


def test_identical_clouds_cost_nothing() -> None:
    """W(X, X) = 0 when the points are separated by far more than sqrt(eps): the entropic plan is the
    identity coupling up to exp(-spacing^2 / eps) = exp(-1000)."""
    points = lattice(1.0)[None]
    assert sinkhorn_cost(points, points, eps=1e-3, n_iters=10).item() == pytest.approx(0.0, abs=1e-12)


def test_unrolled_gradient_passes_gradcheck() -> None:
    """float64 autograd through 20 unconverged iterations against torch's finite differences."""
    generator = torch.Generator().manual_seed(7)
    x = torch.rand(2, 4, 3, generator=generator, dtype=torch.float64, requires_grad=True)
    y = torch.rand(2, 5, 3, generator=generator, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: sinkhorn_cost(a, b, eps=0.1, n_iters=20), (x, y))


def central_difference(function, x: torch.Tensor, step: float = 1e-6) -> torch.Tensor:
    """Central finite-difference gradient of a batched function (B,) of x (1, m, 3): every perturbed copy of
    x is one batch item of a single call."""
    count = x.numel()
    offsets = step * torch.eye(count, dtype=x.dtype).reshape(count, *x.shape[1:])
    return ((function(x + offsets) - function(x - offsets)) / (2 * step)).reshape(x.shape)


def test_envelope_gradient_is_that_of_the_regularised_cost() -> None:
    """Envelope theorem: at the converged plan, d/dx [<P, C> - eps H(P)] = sum_j P_ij dC_ij/dx, which is what
    grad="envelope" returns. Checked against finite differences of the converged regularised value on random
    unit-cube clouds at eps = 0.05, where the plan is diffuse and the entropy term is not negligible."""
    generator = torch.Generator().manual_seed(8)
    x = torch.rand(1, 5, 3, generator=generator, dtype=torch.float64, requires_grad=True)
    y = torch.rand(1, 6, 3, generator=generator, dtype=torch.float64)
    sinkhorn_cost(x, y, eps=0.05, n_iters=1000, grad="envelope").sum().backward()
    expected = central_difference(lambda a: regularised_value(a, y.expand(a.shape[0], -1, -1), 0.05, 1000), x.detach())
    torch.testing.assert_close(x.grad, expected, rtol=1e-5, atol=1e-8)


def test_envelope_equals_unrolled_and_finite_differences_on_an_easy_pair() -> None:
    """On well-separated points (1 m lattice, 5 cm noise, eps = 0.01) the converged plan is the optimal
    permutation up to exp(-~90), so its entropy is constant to that precision and all three gradients of
    <P, C> coincide: unrolled, envelope (2 sum_j P_ij (x_i - y_j)) and finite differences of the value."""
    generator = torch.Generator().manual_seed(9)
    points = lattice(1.0)[:8]
    x0 = points[None]
    y = (points + 0.05 * torch.randn(points.shape, generator=generator, dtype=torch.float64))[None]
    gradients = {}
    for grad in ("unrolled", "envelope"):
        x = x0.clone().requires_grad_(True)
        sinkhorn_cost(x, y, eps=0.01, n_iters=200, grad=grad).sum().backward()
        gradients[grad] = x.grad
    torch.testing.assert_close(gradients["envelope"], gradients["unrolled"], rtol=1e-8, atol=1e-12)
    torch.testing.assert_close(gradients["envelope"], 2.0 * (x0 - y) / 8, rtol=1e-8, atol=1e-12)
    expected = central_difference(lambda a: sinkhorn_cost(a, y.expand(a.shape[0], -1, -1), 0.01, 200), x0)
    torch.testing.assert_close(gradients["envelope"], expected, rtol=1e-6, atol=1e-9)


def test_envelope_and_unrolled_values_agree() -> None:
    """Both modes compute the same forward value; only the backward differs."""
    generator = torch.Generator().manual_seed(10)
    x, y = road_like_clouds(2, 50, generator)
    torch.testing.assert_close(
        sinkhorn_cost(x, y, 1e-3, 100, grad="envelope"), sinkhorn_cost(x, y, 1e-3, 100, grad="unrolled")
    )


def test_bad_arguments_are_reported() -> None:
    x = torch.rand(1, 4, 3)
    with pytest.raises(ValueError, match="grad must be one of unrolled, envelope, got 'implicit'"):
        sinkhorn_cost(x, x, grad="implicit")
    with pytest.raises(ValueError, match="eps must be positive"):
        sinkhorn_cost(x, x, eps=0.0)
    with pytest.raises(ValueError, match="n_iters must be at least 1"):
        sinkhorn_cost(x, x, n_iters=0)
    with pytest.raises(ValueError, match=r"must have shape \(B, m, D\)"):
        sinkhorn_cost(x[0], x[0])
    with pytest.raises(ValueError, match="share batch size"):
        sinkhorn_cost(x, torch.rand(2, 4, 3))
