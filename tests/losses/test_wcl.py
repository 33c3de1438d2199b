"""Tests of the Wasserstein consistency loss on hand-made depth maps, poses and intrinsics."""

from __future__ import annotations

import math

import pytest
import torch

import plgin_train.losses.wcl as wcl_module
from plgin_train.geometry.camera import backproject
from plgin_train.losses import LOSSES
from plgin_train.losses.common import draw_grid_offsets, sample_grid
from plgin_train.losses.wcl import WassersteinConsistencyLoss
from plgin_train.ot import sinkhorn_cost
from plgin_train.schema import DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS
from tests.losses.conftest import ROT_Z_90, identity, intrinsics, make_inputs, random_depth, translations_both_ways


@pytest.fixture(autouse=True)
def one_thread():
    """One intra-op thread: on a small machine shared with other jobs, two OpenMP threads waiting for each other
    make the Sinkhorn reductions 10-30x slower; the results do not depend on the thread count."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_registered_with_needs() -> None:
    assert LOSSES.get("wcl") is WassersteinConsistencyLoss
    assert WassersteinConsistencyLoss.needs == {DEPTH_ALL_FRAMES, POSE_BOTH_DIRECTIONS}


def test_paper_grid_has_832_points() -> None:
    """At 128 x 416 with (n_c, n_r) = (16, 4): 128 / 16 = 8 rows and 416 / 4 = 104 columns for every offset."""
    image = torch.zeros(1, 3, 128, 416)
    for m_c, m_r in [(0, 0), (15, 3), (7, 2)]:
        assert sample_grid(image, 16, 4, m_c, m_r).shape == (1, 3, 832)


def test_loss_feeds_832_points_to_sinkhorn(monkeypatch: pytest.MonkeyPatch) -> None:
    """The loss hands Sinkhorn (2 terms x 2 sources x B, 832, 3) clouds at the paper's resolution and grid."""
    shapes = []

    def recording_sinkhorn(x, y, eps, n_iters, **options):
        shapes.append((tuple(x.shape), tuple(y.shape), eps, n_iters, options))
        return x.new_zeros(x.shape[0])

    monkeypatch.setattr(wcl_module, "sinkhorn_cost", recording_sinkhorn)
    depth = torch.ones(2, 1, 128, 416)
    batch, outputs = make_inputs(
        {0: depth, -1: depth, 1: depth}, {(0, f): identity(2) for f in (-1, 1)} | {(f, 0): identity(2) for f in (-1, 1)}
    )
    WassersteinConsistencyLoss()(batch, outputs)
    paper = {"backend": "unrolled", "anneal": False, "anneal_iters": None, "tol": None, "tau": None}
    assert shapes == [((8, 832, 3), (8, 832, 3), 1e-3, 100, paper)]
    shapes.clear()
    loss = WassersteinConsistencyLoss(
        backend="online", anneal=True, anneal_iters=50, tol=1e-3, tau=0.1, tile=512, truncate=False
    )
    loss(batch, outputs)
    options = {
        "backend": "online",
        "anneal": True,
        "anneal_iters": 50,
        "tol": 1e-3,
        "tau": 0.1,
        "tile": 512,
        "fuse": None,
        "truncate": False,
    }
    assert shapes == [((8, 832, 3), (8, 832, 3), 1e-3, 100, options)]
    assert loss.grad == "envelope" and WassersteinConsistencyLoss(grad="envelope").backend == "envelope"
    with pytest.raises(ValueError, match="wcl: truncate applies to backend 'online' only"):
        WassersteinConsistencyLoss(backend="envelope", truncate=True)


def test_offsets_cover_every_pixel_and_follow_the_global_seed() -> None:
    """Over 200 seeded draws every one of the 4 x 3 offset pairs occurs (missing one has probability
    12 (11/12)^200 ~ 3e-7), so the union of the sampled pixels is the whole 8 x 12 image; the same seed
    gives the same offsets, and offsets stay in [0, n) for each interval."""
    index = torch.arange(96.0).reshape(1, 1, 8, 12)
    torch.manual_seed(0)
    seen = set()
    offsets = []
    for _ in range(200):
        m_c, m_r = draw_grid_offsets(4, 3, 8, 12)
        assert 0 <= m_c < 4 and 0 <= m_r < 3
        offsets.append((m_c, m_r))
        seen.update(int(v) for v in sample_grid(index, 4, 3, m_c, m_r).flatten())
    assert seen == set(range(96))
    torch.manual_seed(0)
    assert [draw_grid_offsets(4, 3, 8, 12) for _ in range(200)] == offsets


def test_offsets_on_an_image_smaller_than_the_interval() -> None:
    """A coarse scale of height 4 with n_c = 16 still samples a row: offsets are drawn below min(n_c, H)."""
    torch.manual_seed(1)
    for _ in range(50):
        m_c, m_r = draw_grid_offsets(16, 4, 4, 13)
        assert 0 <= m_c < 4 and 0 <= m_r < 4
    with pytest.raises(ValueError, match=r"offsets \(m_c, m_r\) = \(5, 0\)"):
        sample_grid(torch.zeros(1, 3, 4, 13), 16, 4, 5, 0)


def test_zero_for_identical_clouds() -> None:
    """Identity poses and equal depth maps: every term is W(X, X) on the same sampled points. At convergence
    the entropic plan P beats the identity coupling I/n on <P, C> - eps H(P), so
    <P, C> <= eps (H(P) - H(I/n)) <= eps (2 log n + 1 - log n - 1) = eps log n. Here the points are >= 0.5 m
    apart, so the plan is I/n up to exp(-0.25 / 1e-3) and the value is ~0, far below that bound."""
    depth = random_depth(2, 32, 24, seed=0)
    batch, outputs = make_inputs(
        {0: depth, -1: depth.clone(), 1: depth.clone()},
        {(0, f): identity(2) for f in (-1, 1)} | {(f, 0): identity(2) for f in (-1, 1)},
    )
    loss = WassersteinConsistencyLoss(weight=1.0)(batch, outputs)["wcl"]
    points = math.ceil(32 / 16) * math.ceil(24 / 4)
    assert 0.0 <= loss.item() <= 2 * 2 * 1e-3 * math.log(points)
    assert loss.item() < 1e-9


def test_zero_under_a_true_rotation_and_positive_with_swapped_directions() -> None:
    """Camera B is camera A rotated by +90 degrees about the optical axis: ("T", 0, f) = R maps
    (X, Y, Z) -> (-Y, X, Z). With a square 8 x 8 image, focal 10 and principal point 3.5, pixel (u, v) of A
    lands exactly on pixel (7 - v, u) of B, so D_B[i, j] = D_A[7 - j, i] and, sampling every pixel, Q_A^B =
    R^T Q_B^B is Q_A^A up to a permutation: the loss vanishes. Swapping the two transforms rotates B's cloud
    by R instead of R^T, i.e. Q_A^A turned by 180 degrees, which a random depth map does not match."""
    depth_a = random_depth(2, 8, 8, seed=1)
    depth_b = depth_a.flip(-2).transpose(-2, -1)
    rotation = ROT_Z_90.expand(2, 4, 4).clone()
    loss = WassersteinConsistencyLoss(weight=1.0, n_c=1, n_r=1, frame_ids=(0, 1))
    batch, outputs = make_inputs({0: depth_a, 1: depth_b}, {(0, 1): rotation, (1, 0): rotation.transpose(1, 2)})
    assert loss(batch, outputs)["wcl"].item() < 1e-6
    batch, outputs = make_inputs({0: depth_a, 1: depth_b}, {(0, 1): rotation.transpose(1, 2), (1, 0): rotation})
    assert loss(batch, outputs)["wcl"].item() > 1.0


def test_scaled_depth_gives_the_hand_computed_value() -> None:
    """Identity poses, D_B = 1.01 D_A, every pixel sampled: Q_B = 1.01 Q_A point by point. The displacement
    0.01 |q| <= 0.15 m is small against the >= 0.5 m spacing, so the optimal (and entropic, up to
    exp(-~200)) plan is the identity coupling and each term is mean_i |0.01 q_i|^2; the loss is
    weight * 2 terms * mean_b mean_i |0.01 q_i|^2 for one source."""
    depth = random_depth(2, 6, 9, seed=2)
    batch, outputs = make_inputs({0: depth, 1: 1.01 * depth}, {(0, 1): identity(2), (1, 0): identity(2)})
    loss = WassersteinConsistencyLoss(weight=0.5, n_c=1, n_r=1, frame_ids=(0, 1))(batch, outputs)["wcl"]
    points = backproject(depth, batch[("inv_K", 0)])
    expected = 0.5 * 2 * (0.01 * points).square().sum(1).mean()
    assert loss.item() == pytest.approx(expected.item(), rel=1e-4)
    assert loss.item() > 1e-4


def test_learned_intrinsics_in_the_outputs_are_used() -> None:
    """A pose network that learns the camera writes ("K", s) / ("inv_K", s) into the outputs (Gordon et al.);
    WCL must back-project with those, as the photometric terms warp with them. Same setting as the test above:
    with the outputs' inv_K halved, every point is half as far from the origin, so the loss is the hand value
    of the test above for the halved points, 0.25 of the calibration's value."""
    depth = random_depth(2, 6, 9, seed=2)
    batch, outputs = make_inputs({0: depth, 1: 1.01 * depth}, {(0, 1): identity(2), (1, 0): identity(2)})
    loss = WassersteinConsistencyLoss(weight=0.5, n_c=1, n_r=1, frame_ids=(0, 1))
    with_calibration = loss(batch, outputs)["wcl"]
    learned_inv_K = batch[("inv_K", 0)].clone()
    learned_inv_K[:, :3, :3] *= 0.5
    outputs.update({("K", 0): torch.linalg.inv(learned_inv_K), ("inv_K", 0): learned_inv_K})
    with_learned = loss(batch, outputs)["wcl"]
    points = backproject(depth, learned_inv_K)
    assert with_learned.item() == pytest.approx((0.5 * 2 * (0.01 * points).square().sum(1).mean()).item(), rel=1e-4)
    assert with_learned.item() == pytest.approx(0.25 * with_calibration.item(), rel=1e-4)


def test_scales_are_averaged() -> None:
    """scales = (0, 1) gives the mean of the single-scale losses (every pixel sampled: no random grid)."""
    depths = {0: random_depth(1, 6, 9, seed=3), 1: random_depth(1, 6, 9, seed=4)}
    batch, outputs = make_inputs(depths, {(0, 1): identity(1), (1, 0): identity(1)}, scale=0)
    coarse_depths = {0: random_depth(1, 3, 5, seed=5), 1: 1.02 * random_depth(1, 3, 5, seed=5)}
    coarse_batch, coarse_outputs = make_inputs(coarse_depths, {}, scale=1)
    batch.update(coarse_batch)
    outputs.update(coarse_outputs)
    values = {
        scales: WassersteinConsistencyLoss(weight=1.0, n_c=1, n_r=1, scales=scales, frame_ids=(0, 1))(batch, outputs)[
            "wcl"
        ].item()
        for scales in [(0,), (1,), (0, 1)]
    }
    assert values[(0, 1)] == pytest.approx((values[(0,)] + values[(1,)]) / 2, rel=1e-6)
    assert values[(0,)] != pytest.approx(values[(1,)], rel=1e-2)


@pytest.mark.parametrize("grad", ["unrolled", "envelope"])
def test_gradients_reach_both_depths_and_both_poses(grad: str) -> None:
    """With a perturbed depth and a non-identity motion, every input of eq. (2) receives a finite, non-zero
    gradient: D_A, D_B (through Q_A^A, Q_B^B and their transformed copies), T_{A->B} and T_{B->A}."""
    torch.manual_seed(2)
    depth_a = random_depth(2, 16, 24, seed=6).requires_grad_(True)
    depth_b = (1.03 * random_depth(2, 16, 24, seed=6)).requires_grad_(True)
    poses = translations_both_ways({1: [0.1, 0.0, 0.0]}, batch=2, requires_grad=True)
    batch, outputs = make_inputs({0: depth_a, 1: depth_b}, poses)
    loss = WassersteinConsistencyLoss(n_c=4, n_r=4, frame_ids=(0, 1), grad=grad)(batch, outputs)["wcl"]
    loss.backward()
    for tensor in (depth_a, depth_b, *poses.values()):
        assert torch.isfinite(tensor.grad).all()
        assert tensor.grad.abs().sum() > 0


def test_value_matches_direct_sinkhorn_calls() -> None:
    """With reduction "sum" the loss equals weight * sum_f mean_b [W(Q_A^A, T_{B->A} Q_B^B) + W(Q_B^B, T_{A->B}
    Q_A^A)] computed directly with sinkhorn_cost on the full clouds (n_c = n_r = 1), for two sources and a
    non-trivial motion; "mean" (the default) is half of it with these two sources."""
    depths = {f: random_depth(2, 5, 7, seed=10 + f) for f in (0, -1, 1)}
    poses = translations_both_ways({f: [0.05 * f, 0.0, 0.2 * f] for f in (-1, 1)}, batch=2)
    batch, outputs = make_inputs(depths, poses)
    loss = WassersteinConsistencyLoss(weight=2.0, n_c=1, n_r=1, reduction="sum")(batch, outputs)["wcl"]
    mean = WassersteinConsistencyLoss(weight=2.0, n_c=1, n_r=1)(batch, outputs)["wcl"]
    assert mean.item() == pytest.approx(loss.item() / 2, rel=1e-6)
    inv_K = batch[("inv_K", 0)]

    def cloud(f: int, T: torch.Tensor) -> torch.Tensor:
        points = backproject(depths[f], inv_K).flatten(2)
        return (T[:, :3, :3] @ points + T[:, :3, 3:]).transpose(1, 2)

    expected = 0.0
    for f in (-1, 1):
        first = sinkhorn_cost(cloud(0, identity(2)), cloud(f, poses[(f, 0)]))
        second = sinkhorn_cost(cloud(f, identity(2)), cloud(0, poses[(0, f)]))
        expected += (first + second).mean()
    assert loss.item() == pytest.approx(2.0 * expected.item(), rel=1e-5)


def one_point_inputs(depth_values: list[float]):
    """4 x 4 constant depth maps (one value per batch item, the same for every frame), sampled with n_c = n_r = 4:
    one point per cloud. ("T", f, 0) and ("T", 0, f) are translations a_f and b_f chosen independently (as the
    pose network's two estimates are, not inverse of each other): a_-1 = (0.3, 0, 0), b_-1 = (0, 0.4, 0),
    a_1 = (0, 0, 1.2), b_1 = (0.5, 0, 0). float64: in float32 the log-domain potentials (C / eps ~ 4000) carry
    rounding errors of ~1e-4 into the plan."""
    depth = torch.tensor(depth_values, dtype=torch.float64).view(-1, 1, 1, 1).expand(-1, 1, 4, 4).clone()
    batch_size = depth.shape[0]
    poses = {}
    for key, translation in {
        (-1, 0): [0.3, 0.0, 0.0],
        (0, -1): [0.0, 0.4, 0.0],
        (1, 0): [0.0, 0.0, 1.2],
        (0, 1): [0.5, 0.0, 0.0],
    }.items():
        poses[key] = identity(batch_size, torch.float64)
        poses[key][:, :3, 3] = torch.tensor(translation, dtype=torch.float64)
    return make_inputs({0: depth, -1: depth.clone(), 1: depth.clone()}, poses)


@pytest.mark.parametrize("backend", ["unrolled", "envelope"])
def test_reductions_and_normalisation_give_hand_numbers(backend: str) -> None:
    """One point per cloud: the only plan with marginals (1) and (1) is P = [[1]], so W~^2(x, y) = |x - y|^2
    exactly. Both frames' point is the same p (same pixel, same depth), so for source f
    L_f = |p - (p + a_f)|^2 + |p - (p + b_f)|^2 = |a_f|^2 + |b_f|^2: L_-1 = 0.09 + 0.16 = 0.25 and
    L_1 = 1.44 + 0.25 = 1.69, whatever the depth. weight 2: "sum" = 2 (0.25 + 1.69) = 3.88, "mean" = 1.94.
    With "mean_depth" both clouds are divided by the joint mean depth d of the pair, so L_f / d^2 with
    d = 5 and 2 for the two batch items: "mean" = 2 * 0.97 * (1/25 + 1/4) / 2 = 0.2813."""
    batch, outputs = one_point_inputs([5.0, 2.0])
    values = {
        (reduction, normalize): WassersteinConsistencyLoss(
            weight=2.0, n_c=4, n_r=4, reduction=reduction, normalize=normalize, backend=backend
        )(batch, outputs)["wcl"].item()
        for reduction in ("mean", "sum")
        for normalize in ("none", "mean_depth")
    }
    assert values[("sum", "none")] == pytest.approx(3.88, rel=1e-9)
    assert values[("mean", "none")] == pytest.approx(1.94, rel=1e-9)
    assert values[("mean", "mean_depth")] == pytest.approx(0.97 * (1 / 25 + 1 / 4), rel=1e-9)
    assert values[("sum", "mean_depth")] == pytest.approx(2 * 0.97 * (1 / 25 + 1 / 4), rel=1e-9)


def test_normalize_none_is_the_unnormalised_batched_call() -> None:
    """normalize "none" computes exactly (bit for bit) the formula without a normaliser: one batched
    sinkhorn_cost call on [Q_A^A, Q_B^B] against [T_{B->A} Q_B^B, T_{A->B} Q_A^A] per source, on the grid the
    seeded offsets give, summed and divided by B (reduction "sum") or by B times the number of sources ("mean")."""
    depths = {f: random_depth(2, 16, 24, seed=30 + f) for f in (0, -1, 1)}
    poses = translations_both_ways({f: [0.1 * f, 0.02, 0.3 * f] for f in (-1, 1)}, batch=2)
    batch, outputs = make_inputs(depths, poses)
    inv_K = batch[("inv_K", 0)]
    for reduction, pairs in [("sum", 2), ("mean", 4)]:
        torch.manual_seed(3)
        value = WassersteinConsistencyLoss(weight=0.7, n_c=4, n_r=3, reduction=reduction)(batch, outputs)["wcl"]
        torch.manual_seed(3)
        m_c, m_r = draw_grid_offsets(4, 3, 16, 24)

        def cloud(f: int, m_c: torch.Tensor = m_c, m_r: torch.Tensor = m_r) -> torch.Tensor:
            return sample_grid(backproject(depths[f], inv_K), 4, 3, m_c, m_r)

        def moved(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
            return T[:, :3, :3] @ points + T[:, :3, 3:]

        firsts, seconds = [], []
        for f in (-1, 1):
            firsts += [cloud(0), cloud(f)]
            seconds += [moved(poses[(f, 0)], cloud(f)), moved(poses[(0, f)], cloud(0))]
        cost = sinkhorn_cost(torch.cat(firsts).transpose(1, 2), torch.cat(seconds).transpose(1, 2))
        assert torch.equal(value, 0.7 * (cost.sum() / pairs))


def scaled_inputs(factor: float, alpha: torch.Tensor):
    """float64 depths of two sources (6 x 9, in [5, 10] m) and rotating, translating motions whose two directions
    are independent estimates (not inverses), with depths and translations multiplied by ``factor * alpha``."""
    depths = {f: factor * alpha * random_depth(2, 6, 9, seed=40 + f).double() for f in (0, -1, 1)}
    motions = {
        (0, -1): (0.02, [0.1, 0.0, -0.9]),
        (-1, 0): (-0.03, [-0.12, 0.01, 1.0]),
        (0, 1): (-0.01, [0.0, 0.05, 1.1]),
        (1, 0): (0.015, [0.02, -0.04, -1.0]),
    }
    poses = {}
    for (a, b), (angle, translation) in motions.items():
        c, s = math.cos(angle), math.sin(angle)
        rotation = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)
        T = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
        T[:, :3, :3] = rotation
        T[:, :3, 3] = factor * alpha * torch.tensor(translation, dtype=torch.float64)
        poses[(a, b)] = T
    return make_inputs(depths, poses), depths


@pytest.mark.parametrize("backend", ["unrolled", "envelope"])
def test_mean_depth_normalisation_is_scale_invariant(backend: str) -> None:
    """Scaling every depth and translation by k scales every cloud and the pair's joint mean depth by k, so the
    normalised clouds, hence the Sinkhorn iterations and the loss, do not change (float64, to 1e-6 here and in
    practice to rounding). With a global scale factor alpha multiplying depths and translations inside the graph,
    dL/dalpha = 0 at any k: the normaliser is differentiated, so shrinking the scene does not lower the loss.
    The depth gradient scales as 1/k (L(k D) = L(D)). Without normalisation the loss grows with the scale
    (about k^2) and dL/dalpha > 0: that is the reward for shrinking that the normaliser removes."""
    results = {}
    for normalize in ("none", "mean_depth"):
        for factor in (1.0, 0.3, 4.0):
            alpha = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
            (batch, outputs), depths = scaled_inputs(factor, alpha)
            loss = WassersteinConsistencyLoss(weight=1.0, n_c=1, n_r=1, normalize=normalize, backend=backend)
            value = loss(batch, outputs)["wcl"]
            d_alpha, d_depth = torch.autograd.grad(value, [alpha, depths[0]])
            results[normalize, factor] = value.item(), d_alpha.item(), d_depth
    reference, _, depth_gradient = results["mean_depth", 1.0]
    assert reference > 1e-3
    for factor in (1.0, 0.3, 4.0):
        value, d_alpha, d_depth = results["mean_depth", factor]
        assert value == pytest.approx(reference, rel=1e-6)
        assert abs(d_alpha) < 1e-6 * reference
        torch.testing.assert_close(factor * d_depth, depth_gradient, rtol=1e-6, atol=1e-12)
    unnormalised = {factor: results["none", factor] for factor in (0.3, 1.0, 4.0)}
    for factor in (0.3, 4.0):
        assert 0.5 < unnormalised[factor][0] / unnormalised[1.0][0] / factor**2 < 2.0
    assert all(d_alpha > value for value, d_alpha, _ in unnormalised.values())


def test_eps_defaults_follow_the_normaliser() -> None:
    """eps: the paper's 1e-3 m^2 without normalisation, 1e-4 (sqrt = 1 % of the mean depth) with mean_depth;
    an explicit eps wins."""
    assert WassersteinConsistencyLoss().eps == 1e-3
    assert WassersteinConsistencyLoss(normalize="mean_depth").eps == 1e-4
    assert WassersteinConsistencyLoss(normalize="mean_depth", eps=3e-4).eps == 3e-4
    assert (WassersteinConsistencyLoss().reduction, WassersteinConsistencyLoss().normalize) == ("mean", "none")


def moved_inputs(batch_size: int = 2):
    """float64 depths of two sources and a non-trivial motion (5 x 7 images, every pixel sampled below)."""
    depths = {f: random_depth(batch_size, 5, 7, seed=20 + f).double().requires_grad_(True) for f in (0, -1, 1)}
    poses = translations_both_ways({f: [0.05 * f, 0.0, 0.2 * f] for f in (-1, 1)}, batch_size, torch.float64)
    return make_inputs(depths, poses), depths


@pytest.mark.parametrize("backend", ["envelope", "online"])
def test_backends_give_the_unrolled_loss(backend: str) -> None:
    """Every backend runs the same Sinkhorn iteration: the loss value equals the unrolled one (float64, 1e-10);
    the depth gradients are those of the envelope backend whichever envelope engine computes them."""
    (batch, outputs), depths = moved_inputs()
    torch.manual_seed(0)
    expected = WassersteinConsistencyLoss(weight=1.0, n_c=1, n_r=1)(batch, outputs)["wcl"]
    torch.manual_seed(0)
    value = WassersteinConsistencyLoss(weight=1.0, n_c=1, n_r=1, backend=backend)(batch, outputs)["wcl"]
    assert value.item() == pytest.approx(expected.item(), rel=1e-10)
    gradient = torch.autograd.grad(value, depths[0])[0]
    reference = WassersteinConsistencyLoss(weight=1.0, n_c=1, n_r=1, backend="envelope")(batch, outputs)["wcl"]
    torch.testing.assert_close(gradient, torch.autograd.grad(reference, depths[0])[0], rtol=1e-9, atol=1e-14)


def test_points_outside_the_other_view_are_masked() -> None:
    """Both cameras look at the plane Z = 5 m (8 x 8 images, focal 10, principal point 3.5); B is A moved 1 m
    along +x, so ("T", 0, 1) = translation by -1 m and a point at column u of A is at column u - 2 of B. A's
    columns 0-1 are outside B and B's columns 6-7 are outside A (their points in A's frame are at columns 8-9).
    Unmasked, each term transports a 6-column overlap plus two unmatched columns 8 x 0.5 m apart: the loss is
    large. Masked, both terms compare the same 6 x 8 points exactly (0.5 m apart, so the plan is the identity up to
    exp(-250)): the loss vanishes."""
    depth = torch.full((1, 1, 8, 8), 5.0)
    batch, outputs = make_inputs({0: depth, 1: depth.clone()}, translations_both_ways({1: [-1.0, 0.0, 0.0]}, batch=1))
    unmasked = WassersteinConsistencyLoss(weight=1.0, n_c=1, n_r=1, frame_ids=(0, 1))(batch, outputs)["wcl"]
    masked = WassersteinConsistencyLoss(weight=1.0, n_c=1, n_r=1, frame_ids=(0, 1), mask_outside=True)
    assert unmasked.item() > 0.1
    assert masked(batch, outputs)["wcl"].item() < 1e-6
    seen = wcl_module.inside_view(
        backproject(depth, batch[("inv_K", 0)]).flatten(2) + torch.tensor([[-1.0], [0], [0]]), batch[("K", 0)], 8, 8
    )
    assert seen.reshape(8, 8).sum(0).tolist() == [0, 0, 8, 8, 8, 8, 8, 8]


def test_inside_view_rejects_points_behind_the_camera() -> None:
    """A point on the optical axis is seen in front of the camera and not behind it; one projecting half a pixel
    beyond the last pixel centre (column W - 0.5) is still inside, a bit further is not."""
    K = intrinsics(1, 8, 8)
    points = torch.tensor([[[0.0, 0.0, 0.4, 0.41], [0.0, 0.0, 0.0, 0.0], [1.0, -1.0, 1.0, 1.0]]])
    assert wcl_module.inside_view(points, K, 8, 8).tolist() == [[True, False, True, False]]


def test_bad_configuration_and_missing_keys_are_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="wcl: grad must be one of unrolled, envelope"):
        WassersteinConsistencyLoss(grad="implicit")
    with pytest.raises(ValueError, match="wcl: backend must be one of unrolled, envelope, online, keops"):
        WassersteinConsistencyLoss(backend="sparse")
    with pytest.raises(ValueError, match="wcl: tau must be positive"):
        WassersteinConsistencyLoss(tau=0.0)
    with pytest.raises(ValueError, match="wcl: anneal_iters needs anneal=True"):
        WassersteinConsistencyLoss(anneal_iters=5)
    monkeypatch.setattr(wcl_module, "keops_available", lambda: False)
    with pytest.raises(ImportError, match="wcl: backend 'keops' needs pykeops \\(pip install pykeops\\)"):
        WassersteinConsistencyLoss(backend="keops")
    with pytest.raises(ValueError, match="wcl: frame_ids must contain the target frame 0"):
        WassersteinConsistencyLoss(frame_ids=(-1, 1))
    with pytest.raises(ValueError, match="wcl: grid intervals n_c and n_r must be >= 1"):
        WassersteinConsistencyLoss(n_c=0)
    with pytest.raises(ValueError, match="wcl: scales must be a non-empty list"):
        WassersteinConsistencyLoss(scales=())
    with pytest.raises(ValueError, match="wcl: reduction must be one of mean, sum, got 'max'"):
        WassersteinConsistencyLoss(reduction="max")
    with pytest.raises(ValueError, match="wcl: normalize must be one of none, mean_depth, got 'median'"):
        WassersteinConsistencyLoss(normalize="median")
    depth = torch.ones(1, 1, 4, 4)
    batch, outputs = make_inputs({0: depth, 1: depth}, {(0, 1): identity(1)})
    with pytest.raises(KeyError, match=r"wcl: outputs has no key \('T', 1, 0\)"):
        WassersteinConsistencyLoss(frame_ids=(0, 1))(batch, outputs)
    outputs[("T", 1, 0)] = identity(1)
    del batch[("K", 0)]
    with pytest.raises(KeyError, match=r"wcl: batch has no key \('K', 0\)"):
        WassersteinConsistencyLoss(frame_ids=(0, 1), mask_outside=True)(batch, outputs)


def test_half_precision_inputs_are_computed_in_float32() -> None:
    """Under bfloat16 autocast with bfloat16 depths, poses and intrinsics, the loss runs in float32: it equals
    the float32 loss of the same (bfloat16-rounded) values, instead of rounding 10 m coordinates to ~4 cm."""
    depth = random_depth(1, 6, 9, seed=7)
    batch, outputs = make_inputs({0: depth, 1: 1.01 * depth}, {(0, 1): identity(1), (1, 0): identity(1)})
    batch16 = {k: v.bfloat16() for k, v in batch.items()}
    outputs16 = {k: v.bfloat16() for k, v in outputs.items()}
    loss = WassersteinConsistencyLoss(n_c=1, n_r=1, frame_ids=(0, 1))
    with torch.autocast(device_type="cpu", dtype=torch.bfloat16):
        value = loss(batch16, outputs16)["wcl"]
    reference = loss({k: v.float() for k, v in batch16.items()}, {k: v.float() for k, v in outputs16.items()})["wcl"]
    assert value.dtype == torch.float32
    assert value.item() == pytest.approx(reference.item(), rel=1e-6)
