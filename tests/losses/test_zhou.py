"""Tests of Zhou et al.'s view-synthesis loss and explainability regulariser on hand-made inputs."""

from __future__ import annotations

import math

import pytest
import torch

from plgin_train.losses import LOSSES
from plgin_train.losses.zhou import ExplainabilityRegularizer, ViewSynthesisL1
from plgin_train.schema import EXPLAINABILITY_MASK


def intrinsics(focal: float, height: int, width: int, batch: int = 1) -> torch.Tensor:
    """(B, 4, 4) intrinsics with a centred principal point."""
    K = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2] = focal, focal, (width - 1) / 2, (height - 1) / 2
    return K


def translation_x(tx: float, batch: int = 1) -> torch.Tensor:
    T = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    T[:, 0, 3] = tx
    return T


def rows(values: list[float], height: int = 2) -> torch.Tensor:
    """(1, 3, height, len(values)) image whose every row and channel is ``values``."""
    return torch.tensor(values, dtype=torch.float64).expand(1, 3, height, len(values)).contiguous()


def hand_example(scale: int = 0) -> tuple[dict, dict]:
    """2x4 images at ``scale`` with f = 4 there, depth Z = 4: a translation tx = +-1 shifts samples by
    f tx / Z = +-1 pixel.

    target [3, 1, 4, 0.5]; source +1 [0, 1, 3, 6] sampled at u + 1 -> [1, 3, 6, (u = 4: outside)];
    source -1 constant 2 sampled at u - 1 -> [(u = -1: outside), 2, 2, 2]. The image spans
    -0.5 <= u <= 3.5, so exactly one column per source is out of view. For scale > 0, ("K", 0) holds the
    finer intrinsics f = 4 * 2^scale, which the loss must not use at this scale."""
    K = intrinsics(4.0, 2, 4)
    batch = {
        ("color", 0, scale): rows([3, 1, 4, 0.5]),
        ("color", 1, scale): rows([0, 1, 3, 6]),
        ("color", -1, scale): rows([2, 2, 2, 2]),
        ("K", scale): K,
        ("inv_K", scale): torch.linalg.inv(K),
    }
    if scale > 0:
        K0 = intrinsics(4.0 * 2**scale, 2 * 2**scale, 4 * 2**scale)
        batch[("K", 0)], batch[("inv_K", 0)] = K0, torch.linalg.inv(K0)
    outputs = {
        ("depth", 0, scale): torch.full((1, 1, 2, 4), 4.0, dtype=torch.float64),
        ("T", 0, 1): translation_x(1.0),
        ("T", 0, -1): translation_x(-1.0),
    }
    return batch, outputs


@pytest.mark.parametrize("scale", [0, 1])
def test_one_pixel_shift_by_hand(scale: int):
    """On [0, 1] images (pixel_scale 1), out_of_view "exclude": source +1 gives |[1, 3, 6] - [3, 1, 4]| =
    [2, 2, 2] and its last column is out of view (0), mean 6 / 4 = 1.5; source -1 gives |2 - [1, 4, 0.5]| =
    [1, 2, 1.5] with its first column out of view, mean 4.5 / 4 = 1.125. Sum over sources 2.625. The
    references' [-1, 1] images double every difference: 5.25 (pixel_scale 2), times weight 2 = 10.5.
    "mid_grey" (default) adds |0.5 - target| at the out-of-view columns: |0.5 - 0.5| = 0 (source +1, column 3)
    and |0.5 - 3| = 2.5 (source -1, column 0), so source -1 has mean 7 / 4 = 1.75 and the sum is 3.25 (6.5
    doubled). The same at scale 1 with ("K", 1)."""
    batch, outputs = hand_example(scale)

    def loss(**kwargs):
        return ViewSynthesisL1(use_explainability=False, scales=(scale,), **kwargs)(batch, outputs)

    def close(value, expected):
        return torch.allclose(value, torch.tensor(expected, dtype=torch.float64), atol=1e-9)

    assert close(loss(pixel_scale=1.0, out_of_view="exclude")["view_synthesis"], 2.625)
    plain = loss(out_of_view="exclude")
    assert close(plain["view_synthesis"], 5.25)
    assert torch.allclose(plain["_warped"][..., 1:], rows([2, 2, 2]), atol=1e-9)  # source -1 comes first
    assert close(loss(weight=2.0, out_of_view="exclude")["view_synthesis"], 10.5)
    assert close(loss(pixel_scale=1.0)["view_synthesis"], 3.25)
    assert close(loss()["view_synthesis"], 6.5)


@pytest.mark.parametrize("out_of_view,expected", [("exclude", 0.0), ("mid_grey", 6.5)])
def test_out_of_view_pixels_give_no_gradient_to_depth(out_of_view: str, expected: float):
    """A translation of 8 pixels moves every target pixel out of a 4-pixel-wide source. "exclude": the loss is 0
    (not the border-padded error); "mid_grey": each source costs 2 mean|0.5 - [3, 1, 4, 0.5]| =
    2 (2.5 + 0.5 + 3.5 + 0) / 4 = 3.25, 6.5 for both. The depth gets no gradient under either."""
    batch, outputs = hand_example()
    outputs[("T", 0, 1)] = outputs[("T", 0, -1)] = translation_x(8.0)
    depth = outputs[("depth", 0, 0)].clone().requires_grad_()
    outputs[("depth", 0, 0)] = depth
    loss = ViewSynthesisL1(use_explainability=False, out_of_view=out_of_view, scales=(0,))(batch, outputs)
    assert loss["view_synthesis"].item() == pytest.approx(expected, abs=1e-12)
    loss["view_synthesis"].backward()
    assert depth.grad.abs().sum().item() == 0.0


def test_mask_gradient_at_out_of_view_pixels_by_hand():
    """d loss / d mask at a pixel = pixel_scale * error / n, n = 2 x 4 pixels of the mean. Target column 3 is
    set to 0.9. Source -1, column 0 (out of view): "mid_grey" 2 |0.5 - 3| / 8 = 0.625, "exclude" 0; source +1,
    column 3 (out of view): 2 |0.5 - 0.9| / 8 = 0.1, or 0. In view both give the same, e.g. source -1 column 1:
    2 |2 - 1| / 8 = 0.25, column 3: 2 |2 - 0.9| / 8 = 0.275, source +1 column 0: 2 |1 - 3| / 8 = 0.5."""
    batch, outputs = hand_example()
    batch[("color", 0, 0)] = rows([3, 1, 4, 0.9])
    grads = {}
    for mode in ("mid_grey", "exclude"):
        masks = {f: torch.full((1, 1, 2, 4), 0.5, dtype=torch.float64, requires_grad=True) for f in (-1, 1)}
        for f, mask in masks.items():
            outputs[("exp_mask", f, 0)] = mask
        ViewSynthesisL1(out_of_view=mode, scales=(0,))(batch, outputs)["view_synthesis"].backward()
        grads[mode] = {f: mask.grad[0, 0] for f, mask in masks.items()}
    expected = {-1: [0.625, 0.25, 0.5, 0.275], 1: [0.5, 0.5, 0.5, 0.1]}
    for f, values in expected.items():
        torch.testing.assert_close(grads["mid_grey"][f], torch.tensor(values, dtype=torch.float64).expand(2, 4))
    torch.testing.assert_close(grads["exclude"][-1][:, 0], torch.zeros(2, dtype=torch.float64))
    torch.testing.assert_close(grads["exclude"][1][:, 3], torch.zeros(2, dtype=torch.float64))
    torch.testing.assert_close(grads["exclude"][-1][:, 1:], grads["mid_grey"][-1][:, 1:])
    torch.testing.assert_close(grads["exclude"][1][:, :3], grads["mid_grey"][1][:, :3])


def test_out_of_view_mode_keeps_depth_and_pose_gradients():
    """With a motion that moves part of the view out of the image, "mid_grey" and "exclude" give identical
    depth and pose gradients (the mid-grey error depends on the target image only)."""
    batch, outputs = random_pyramid()
    outputs[("T", 0, 1)] = translation_x(2.0, batch=2)
    grads = []
    for mode in ("mid_grey", "exclude"):
        depth = outputs[("depth", 0, 0)].detach().clone().requires_grad_()
        pose = outputs[("T", 0, 1)].detach().clone().requires_grad_()
        local = dict(outputs)
        local[("depth", 0, 0)], local[("T", 0, 1)] = depth, pose
        ViewSynthesisL1(out_of_view=mode, scales=(0,))(batch, local)["view_synthesis"].backward()
        grads.append((depth.grad, pose.grad))
    assert grads[0][0].abs().sum() > 0 and grads[0][1].abs().sum() > 0
    assert torch.equal(grads[0][0], grads[1][0]) and torch.equal(grads[0][1], grads[1][1])


def test_explainability_mask_weights_pixels_by_hand():
    """Mask 0.5 on source +1 halves its 1.5 -> 0.75 (its out-of-view pixel costs |0.5 - 0.5| = 0); mask
    [1, 0, 0, 1] on source -1 keeps only the first and last of its errors [2.5 (out of view: |0.5 - 3|), 1, 2,
    1.5]: 4 / 4 = 1. Sum 1.75, doubled for [-1, 1] images: 3.5."""
    batch, outputs = hand_example()
    outputs[("exp_mask", 1, 0)] = torch.full((1, 1, 2, 4), 0.5, dtype=torch.float64)
    outputs[("exp_mask", -1, 0)] = torch.tensor([1.0, 0, 0, 1], dtype=torch.float64).expand(1, 1, 2, 4)
    masked = ViewSynthesisL1(scales=(0,))(batch, outputs)
    assert torch.allclose(masked["view_synthesis"], torch.tensor(3.5, dtype=torch.float64), atol=1e-9)


def random_pyramid(seed: int = 0) -> tuple[dict, dict]:
    """Two scales (8x12 and 4x6), K at scale 1 halved, random images, random depth and a small motion."""
    generator = torch.Generator().manual_seed(seed)
    batch, outputs = {}, {}
    for scale, (height, width) in enumerate(((8, 12), (4, 6))):
        K = intrinsics(10.0 / 2**scale, height, width, batch=2)
        batch[("K", scale)], batch[("inv_K", scale)] = K, torch.linalg.inv(K)
        for f in (0, -1, 1):
            batch[("color", f, scale)] = torch.rand(2, 3, height, width, generator=generator, dtype=torch.float64)
            if f != 0:
                outputs[("exp_mask", f, scale)] = torch.ones(2, 1, height, width, dtype=torch.float64)
        outputs[("depth", 0, scale)] = 5 + torch.rand(2, 1, height, width, generator=generator, dtype=torch.float64)
    outputs[("T", 0, -1)] = translation_x(-0.3, batch=2)
    outputs[("T", 0, 1)] = translation_x(0.4, batch=2)
    return batch, outputs


def test_mask_of_ones_equals_plain_loss_and_scales_sum():
    """exp_mask = 1 multiplies nothing away: equal to use_explainability=False exactly. Scales are summed:
    the two-scale loss is the scale-0 loss plus the scale-1 loss."""
    batch, outputs = random_pyramid()
    masked = ViewSynthesisL1(scales=(0, 1))(batch, outputs)["view_synthesis"]
    plain = ViewSynthesisL1(use_explainability=False, scales=(0, 1))(batch, outputs)["view_synthesis"]
    assert torch.equal(masked, plain)
    per_scale = [ViewSynthesisL1(scales=(s,))(batch, outputs)["view_synthesis"] for s in (0, 1)]
    assert torch.allclose(masked, per_scale[0] + per_scale[1], atol=1e-12)


def test_view_synthesis_gradients_reach_depth_and_mask():
    batch, outputs = random_pyramid()
    depth = outputs[("depth", 0, 0)].clone().requires_grad_()
    mask = torch.full((2, 1, 8, 12), 0.7, dtype=torch.float64, requires_grad=True)
    outputs[("depth", 0, 0)], outputs[("exp_mask", 1, 0)] = depth, mask
    ViewSynthesisL1(scales=(0,))(batch, outputs)["view_synthesis"].backward()
    assert depth.grad.abs().sum() > 0 and mask.grad.abs().sum() > 0


def test_explainability_regularizer_values():
    """Cross-entropy against ones from the logit z: -log sigmoid(z) = log(1 + e^-z). z = 0 (mask 0.5) gives log 2
    per (source, scale), so 2 sources x 2 scales x 0.2 x log 2; z = 60 gives log(1 + e^-60) = e^-60 to float64
    precision."""
    reg = ExplainabilityRegularizer(scales=(0, 1))
    logits = {
        ("exp_logit", f, s): torch.zeros(1, 1, 4 // 2**s, 6 // 2**s, dtype=torch.float64)
        for f in (-1, 1)
        for s in (0, 1)
    }
    assert torch.allclose(reg({}, logits)["explainability"], torch.tensor(4 * 0.2 * math.log(2), dtype=torch.float64))
    large = {key: torch.full_like(value, 60.0) for key, value in logits.items()}
    assert reg({}, large)["explainability"].item() == pytest.approx(4 * 0.2 * math.exp(-60), rel=1e-12)


@pytest.mark.parametrize("logit", [-20.0, -200.0])
def test_explainability_regularizer_gradient_has_no_dead_zone(logit: float):
    """d/dz of weight * mean(-log sigmoid(z)) over n pixels is -weight (1 - sigmoid(z)) / n = -weight sigmoid(-z)
    / n. At z = -20 (mask 2e-9, below any clamp of the mask) with n = 4 x 6, weight 0.2: -0.2 sigmoid(20) / 24
    = -0.2 / (24 (1 + e^-20)); at z = -200 it is -0.2 / 24 to float64 precision, with the value 200 (finite)."""
    reg = ExplainabilityRegularizer(frame_ids=(0, 1), scales=(0,))
    z = torch.full((1, 1, 4, 6), logit, dtype=torch.float64, requires_grad=True)
    value = reg({}, {("exp_logit", 1, 0): z})["explainability"]
    value.backward()
    expected = -0.2 / (24 * (1 + math.exp(logit)))
    torch.testing.assert_close(z.grad, torch.full_like(z, expected), rtol=1e-12, atol=0)
    assert value.item() == pytest.approx(0.2 * (-logit + math.log1p(math.exp(logit))), rel=1e-12)


def test_needs_and_registry():
    assert ViewSynthesisL1().needs == frozenset({EXPLAINABILITY_MASK})
    assert ViewSynthesisL1(use_explainability=False).needs == frozenset()
    assert ExplainabilityRegularizer.needs == frozenset({EXPLAINABILITY_MASK})
    params = {"use_explainability": False}
    built = LOSSES.build("view_synthesis_l1", params, where="losses.0", frame_ids=(0, 1), scales=(0,))
    assert isinstance(built, ViewSynthesisL1) and built.source_ids == [1] and built.needs == frozenset()
    reg = LOSSES.build("explainability", {}, where="losses.1", frame_ids=(0, -1, 1), scales=(0, 1))
    assert isinstance(reg, ExplainabilityRegularizer) and reg.weight == 0.2


def test_zhou_errors():
    with pytest.raises(ValueError, match="frame_ids .* no source"):
        ViewSynthesisL1(frame_ids=(0,))
    with pytest.raises(ValueError, match="scales must not be empty"):
        ExplainabilityRegularizer(scales=())
    with pytest.raises(ValueError, match="pixel_scale must be positive"):
        ViewSynthesisL1(pixel_scale=0.0)
    batch, outputs = hand_example()
    with pytest.raises(KeyError, match=r"outputs has no key \('exp_mask', -1, 0\)"):
        ViewSynthesisL1(scales=(0,))(batch, outputs)
    outputs[("exp_mask", -1, 0)] = torch.ones(1, 1, 1, 2, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"exp_mask', -1, 0\)\] has shape \(1, 1, 1, 2\), expected \(1, 1, 2, 4\)"):
        ViewSynthesisL1(scales=(0,))(batch, outputs)
