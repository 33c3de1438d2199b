"""Tests of the edge-aware (monodepth2) and second-order (Zhou et al.) smoothness terms on hand-made maps."""

from __future__ import annotations

import math

import pytest
import torch

from plgin_train.losses import LOSSES
from plgin_train.losses.smoothness import (
    EdgeAwareSmoothness,
    SecondOrderSmoothness,
    edge_aware_smoothness,
    second_order_smoothness,
)
from plgin_train.schema import DEPTH_ALL_FRAMES


def coordinates(height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(1, 1, H, W) column index u and row index v, float64."""
    v, u = torch.meshgrid(
        torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64), indexing="ij"
    )
    return u[None, None], v[None, None]


def flat_image(height: int, width: int) -> torch.Tensor:
    return torch.full((1, 3, height, width), 0.5, dtype=torch.float64)


def test_constant_disparity_is_smooth():
    disp = torch.full((2, 1, 6, 7), 0.3, dtype=torch.float64)
    image = torch.rand(2, 3, 6, 7, dtype=torch.float64)
    assert edge_aware_smoothness(disp, image).item() == 0.0
    assert second_order_smoothness(disp).item() == 0.0


def test_linear_ramp():
    """d = 0.3 u + 0.2 v on a flat image: every x-difference is 0.3, every y-difference 0.2 and exp(0) = 1,
    so the first-order term is 0.3 + 0.2 = 0.5; all second differences vanish."""
    u, v = coordinates(6, 8)
    disp = 0.3 * u + 0.2 * v
    assert torch.allclose(edge_aware_smoothness(disp, flat_image(6, 8)), torch.tensor(0.5, dtype=torch.float64))
    assert torch.allclose(second_order_smoothness(disp), torch.tensor(0.0, dtype=torch.float64), atol=1e-12)


def test_image_edge_reduces_penalty_by_exp_minus_gradient():
    """A vertical step of height h = 0.7 in every channel between columns 3 and 4 of an 8-wide image and
    d = 0.3 u: of the 7 x-differences per row, one is weighted exp(-0.7) and six by 1, so the term is
    0.3 (6 + exp(-0.7)) / 7; y-differences of d are 0."""
    u, _ = coordinates(5, 8)
    image = torch.zeros(1, 3, 5, 8, dtype=torch.float64)
    image[..., 4:] = 0.7
    expected = 0.3 * (6 + math.exp(-0.7)) / 7
    assert torch.allclose(edge_aware_smoothness(0.3 * u, image), torch.tensor(expected, dtype=torch.float64))


def test_edge_weight_uses_channel_mean_of_absolute_gradients():
    """Channel steps +0.6, -0.3, 0 across the edge: mean_c |dx I| = (0.6 + 0.3 + 0) / 3 = 0.3."""
    u, _ = coordinates(4, 6)
    image = torch.zeros(1, 3, 4, 6, dtype=torch.float64)
    image[:, 0, :, 3:] = 0.6
    image[:, 1, :, 3:] = -0.3
    expected = (4 + math.exp(-0.3)) / 5
    assert torch.allclose(edge_aware_smoothness(u, image), torch.tensor(expected, dtype=torch.float64))


def test_second_order_hand_values():
    """d = u^2: dx = 2u + 1, dxx = 2, so the term is 2. d = u v: dx = v, dxy = dyx = 1, dxx = dyy = 0: 2.
    d = u^2 + 3 v^2: dxx = 2 and dyy = 6, mixed 0: 8."""
    u, v = coordinates(5, 6)
    for disp, expected in ((u**2, 2.0), (u * v, 2.0), (u**2 + 3 * v**2, 8.0)):
        assert torch.allclose(second_order_smoothness(disp), torch.tensor(expected, dtype=torch.float64))


def test_edge_aware_module_mean_normalize_and_scale_decay():
    """Scale 0: d = 1 + 0.1 u on 4x5 (mean 1.2), scale 1: d = 2 + 0.4 v on 2x3 (mean 2.2), flat images.

    mean_normalize: slopes become 0.1 / 1.2 and 0.4 / 2.2; scale_decay weights w and w / 2; mean over scales:
    (w 0.1 / 1.2 + w / 2 * 0.4 / 2.2) / 2. Without normalisation or decay: (0.1 + 0.4) / 2 times w."""
    u0, _ = coordinates(4, 5)
    _, v1 = coordinates(2, 3)
    outputs = {("disp", 0, 0): 1 + 0.1 * u0, ("disp", 0, 1): 2 + 0.4 * v1}
    batch = {("color", 0, 0): flat_image(4, 5), ("color", 0, 1): flat_image(2, 3)}
    weight = 1e-3
    result = EdgeAwareSmoothness(weight=weight, scales=(0, 1))(batch, outputs)
    expected = (weight * 0.1 / 1.2 + weight / 2 * 0.4 / 2.2) / 2
    assert set(result) == {"smoothness"}
    assert torch.allclose(result["smoothness"], torch.tensor(expected, dtype=torch.float64), atol=1e-9)
    plain = EdgeAwareSmoothness(weight=weight, mean_normalize=False, scale_decay=False, scales=(0, 1))(batch, outputs)
    assert torch.allclose(plain["smoothness"], torch.tensor(weight * 0.25, dtype=torch.float64))


def test_all_frames_sums_every_frame_like_vid2depth():
    """vid2depth adds the term of every frame of the sequence. Raw disparities on flat images, 3x4, scale 0:
    frame 0 d = 0.1 u (term 0.1), frame -1 d = 0.2 v (0.2), frame 1 d = 0.3 u + 0.4 v (0.7); weight 0.05:
    0.05 (0.1 + 0.2 + 0.7) = 0.05. Frame 0 only: 0.005. The instance then needs depth for every frame."""
    u, v = coordinates(3, 4)
    outputs = {("disp", 0, 0): 0.1 * u, ("disp", -1, 0): 0.2 * v, ("disp", 1, 0): 0.3 * u + 0.4 * v}
    batch = {("color", f, 0): flat_image(3, 4) for f in (0, -1, 1)}
    options = dict(weight=0.05, mean_normalize=False, frame_ids=(0, -1, 1), scales=(0,))
    every = EdgeAwareSmoothness(all_frames=True, **options)
    assert every.needs == frozenset({DEPTH_ALL_FRAMES})
    assert torch.allclose(every(batch, outputs)["smoothness"], torch.tensor(0.05, dtype=torch.float64))
    target = EdgeAwareSmoothness(**options)
    assert target.needs == frozenset()
    assert torch.allclose(target(batch, outputs)["smoothness"], torch.tensor(0.005, dtype=torch.float64))


def test_mean_normalize_makes_term_scale_invariant():
    """Dividing by the mean cancels a global disparity scale: 10 d gives the same term as d."""
    torch.manual_seed(0)
    disp = torch.rand(2, 1, 6, 8, dtype=torch.float64) + 0.1
    batch = {("color", 0, 0): torch.rand(2, 3, 6, 8, dtype=torch.float64)}
    loss = EdgeAwareSmoothness(scales=(0,))
    original = loss(batch, {("disp", 0, 0): disp})["smoothness"]
    assert torch.allclose(original, loss(batch, {("disp", 0, 0): 10 * disp})["smoothness"])


def test_second_order_module_sums_scales_with_decay():
    """Scale 0: d = u^2 (term 2), scale 1: d = u v (term 2); weight 0.5: 0.5 * 2 + 0.25 * 2 = 1.5."""
    u0, _ = coordinates(5, 6)
    u1, v1 = coordinates(3, 4)
    outputs = {("disp", 0, 0): u0**2, ("disp", 0, 1): u1 * v1}
    result = SecondOrderSmoothness(scales=(0, 1))({}, outputs)
    assert torch.allclose(result["smoothness"], torch.tensor(1.5, dtype=torch.float64))


def test_registry_builds_both():
    injected = {"frame_ids": (0, -1, 1), "scales": (0, 1)}
    first = LOSSES.build("edge_aware_smoothness", {"weight": 2e-3}, where="losses.1", **injected)
    second = LOSSES.build("second_order_smoothness", {}, where="losses.2", **injected)
    assert isinstance(first, EdgeAwareSmoothness) and first.weight == 2e-3 and first.scales == [0, 1]
    assert isinstance(second, SecondOrderSmoothness) and second.weight == 0.5


def test_smoothness_errors():
    with pytest.raises(ValueError, match="does not match disp"):
        edge_aware_smoothness(torch.zeros(1, 1, 4, 4), torch.zeros(1, 3, 4, 5))
    with pytest.raises(ValueError, match="disp must have shape"):
        edge_aware_smoothness(torch.zeros(1, 2, 4, 4), torch.zeros(1, 3, 4, 4))
    with pytest.raises(ValueError, match="at least 3x3"):
        second_order_smoothness(torch.zeros(1, 1, 2, 5))
    with pytest.raises(ValueError, match="scales must not be empty"):
        SecondOrderSmoothness(scales=())
    with pytest.raises(KeyError, match=r"outputs has no key \('disp', 0, 1\)"):
        SecondOrderSmoothness(scales=(0, 1))({}, {("disp", 0, 0): torch.zeros(1, 1, 4, 4)})
