"""The Sinkhorn value is a transport cost of unit mass, so it lies in ``[min C, max C]``, in
every backend and dtype, however large the potentials; values and gradients are finite.

Why the bound holds (``plgin_train.ot.core``): the plan is formed from the columns' softmax,
``P_ij = b_j e_ij / sum_k e_kj``, so each column's cost ``sum_i P_ij C_ij / b_j`` is a weighted mean of that
column's costs and the value a weighted mean of those (the weights ``b_j`` sum to 1). Up to rounding: the sums
of at most 40 terms carry a relative error below ``40 u`` (``u`` = 6e-8 in float32, 1.1e-16 in float64), and
the engine's own costs differ from the float64 ones used here by a few ``u`` relative; ``RELATIVE`` allows
that with a margin.
"""

from __future__ import annotations

import math

import pytest
import torch

from plgin_train.ot import sinkhorn_cost, squared_distances
from tests.ot.test_sinkhorn_backends import street_pair

pytestmark = pytest.mark.usefixtures("one_thread")

#: Relative slack of the bounds per dtype (see the module docstring).
RELATIVE = {torch.float32: 1e-5, torch.float64: 1e-12}
KINDS = ("far_apart", "tiny", "huge", "duplicated", "collinear", "one_point")
#: (backend, options): eager online blocks keep the fuzz free of compilation time (the fused kernels only
#: compute the iteration's log-sum-exps; the street test below runs them).
ENGINES = (
    ("unrolled", {}),
    ("envelope", {}),
    ("online", {"fuse": False, "truncate": False}),
    ("online", {"fuse": False, "truncate": True}),
)
SEEDS = range(11)
#: kinds x dtypes x seeds x engines
CASES = len(KINDS) * 2 * len(SEEDS) * len(ENGINES)


def clouds(kind: str, seed: int) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """float64 (1, m, 3) and (1, n, 3) clouds of one kind with 1-40 points each, and Sinkhorn options."""
    generator = torch.Generator().manual_seed(1000 * KINDS.index(kind) + seed)

    def uniform(*shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=generator, dtype=torch.float64)

    m, n = (int(v) for v in torch.randint(1, 41, (2,), generator=generator))
    street = torch.tensor([40.0, 3.0, 58.0], dtype=torch.float64)  # a street patch, 2-60 m deep
    if kind == "far_apart":  # potentials of ~C / eps = 1e8-1e9
        direction = torch.nn.functional.normalize(torch.randn(3, generator=generator, dtype=torch.float64), dim=0)
        x = uniform(m, 3) * street + torch.tensor([-20.0, -1.5, 2.0], dtype=torch.float64)
        y = uniform(n, 3) * street + (300.0 if seed % 2 else 1000.0) * direction
    elif kind == "tiny":  # micrometre clouds: every cost far below eps
        x, y = 1e-6 * uniform(m, 3), 1e-6 * uniform(n, 3)
    elif kind == "huge":  # 10 km from the origin, 1 km across
        x, y = 1e4 + 1e3 * uniform(m, 3), 1e4 + 1e3 * uniform(n, 3)
    elif kind == "duplicated":  # a few distinct points, each many times
        points = uniform(3, 3) * street
        x = points[torch.randint(0, 3, (m,), generator=generator)]
        y = points[torch.randint(0, 3, (n,), generator=generator)] + 0.01 * (seed % 2)
    elif kind == "collinear":
        origin, direction = uniform(3) * street, torch.tensor([1.0, 0.1, 2.0], dtype=torch.float64)
        x = origin + 10.0 * uniform(m, 1) * direction
        y = origin + 10.0 * uniform(n, 1) * direction + 5.0
    else:  # one point on one side or both
        m, n = (1, n) if seed % 3 == 0 else (m, 1) if seed % 3 == 1 else (1, 1)
        x, y = uniform(m, 3) * street, uniform(n, 3) * street
    options = {"eps": (1e-3, 1e-1, 10.0)[seed % 3], "n_iters": 20}
    if seed % 4 == 3:
        options["anneal"] = True
    return x[None], y[None], options


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
@pytest.mark.parametrize("kind", KINDS)
def test_value_is_within_the_costs_and_finite(kind: str, dtype: torch.dtype) -> None:
    """The fuzz: every engine, 11 clouds per kind and dtype (``CASES`` = 528 in all)."""
    assert CASES >= 500
    relative = RELATIVE[dtype]
    for seed in SEEDS:
        x64, y64, options = clouds(kind, seed)
        x, y = x64.to(dtype), y64.to(dtype)
        cost = squared_distances(x.double(), y.double())
        low, high = float(cost.min()) * (1 - relative), float(cost.max()) * (1 + relative)
        for backend, extra in ENGINES:
            x_leaf, y_leaf = x.clone().requires_grad_(True), y.clone().requires_grad_(True)
            value = sinkhorn_cost(x_leaf, y_leaf, backend=backend, **extra, **options)
            grad_x, grad_y = torch.autograd.grad(value.sum(), (x_leaf, y_leaf))
            number = float(value.detach())
            case = f"{kind} {dtype} seed {seed} {backend} {extra} {options}: value {number}, C in [{low}, {high}]"
            assert math.isfinite(number) and low <= number <= high, case
            assert bool(torch.isfinite(grad_x).all() and torch.isfinite(grad_y).all()), case


@pytest.mark.parametrize("shift", [300.0, 1000.0])
def test_street_cloud_far_from_itself_in_float32(shift: float) -> None:
    """An 832-point street cloud against itself shifted by 300 m / 1000 m, eps 1e-3, 100 iterations, float32,
    every engine with its defaults (fused, truncated online blocks): the value stays within [min C, max C] and the
    gradients finite. A plan formed as ``exp(f_i + g_j - C_ij / eps)`` would not: the float32 rounding of
    potentials of ~1e8 scales its mass by ``e^k`` (values far above max C = 117,446 at 300 m, a NaN unrolled
    gradient); the engine's plan with exact column marginals is bounded (``plgin_train.ot.core``). The float64
    value (83,173 at 300 m) is a mean of costs as well; float32 cannot match it closely (the potentials, ~1e8,
    carry an absolute rounding error of several nats), but it is bounded the same way."""
    x64, _ = street_pair(0)
    y64 = x64 + torch.tensor([shift, 0.0, 0.0], dtype=torch.float64)
    cost = squared_distances(x64, y64)
    low, high = float(cost.min()) * (1 - 1e-5), float(cost.max()) * (1 + 1e-5)
    for backend in ("unrolled", "envelope", "online"):
        x, y = x64.float().requires_grad_(True), y64.float().requires_grad_(True)
        value = sinkhorn_cost(x, y, 1e-3, 100, backend=backend)
        grad_x, grad_y = torch.autograd.grad(value.sum(), (x, y))
        assert low <= float(value.detach()) <= high, (backend, float(value.detach()), low, high)
        assert bool(torch.isfinite(grad_x).all() and torch.isfinite(grad_y).all()), backend
