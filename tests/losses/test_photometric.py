"""Tests of monodepth2's photometric loss: SSIM, the photometric error, min-reprojection / auto-masking and
the registered ReprojectionLoss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from plgin_train.geometry.camera import warp_image
from plgin_train.losses import LOSSES
from plgin_train.losses.common import SSIM_C1, SSIM_C2, box_mean3
from plgin_train.losses.photometric import ReprojectionLoss, min_reprojection, photometric_error, ssim
from plgin_train.schema import FULL_RES_DEPTH

HEIGHT, WIDTH, FOCAL = 12, 20, 10.0


def ssim_reference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Plain SSIM dissimilarity: numpy reflect padding, explicit sums over the nine 3x3 window offsets."""
    pad = ((0, 0), (0, 0), (1, 1), (1, 1))
    xp, yp = np.pad(x, pad, mode="reflect"), np.pad(y, pad, mode="reflect")
    height, width = x.shape[2:]

    def window_mean(a: np.ndarray) -> np.ndarray:
        total = np.zeros_like(x)
        for dv in range(3):
            for du in range(3):
                total += a[:, :, dv : dv + height, du : du + width]
        return total / 9.0

    mu_x, mu_y = window_mean(xp), window_mean(yp)
    var_x = window_mean(xp * xp) - mu_x**2
    var_y = window_mean(yp * yp) - mu_y**2
    cov = window_mean(xp * yp) - mu_x * mu_y
    value = ((2 * mu_x * mu_y + SSIM_C1) * (2 * cov + SSIM_C2)) / (
        (mu_x**2 + mu_y**2 + SSIM_C1) * (var_x + var_y + SSIM_C2)
    )
    return np.clip((1 - value) / 2, 0, 1)


def test_ssim_of_image_with_itself_is_zero():
    torch.manual_seed(0)
    image = torch.rand(2, 3, 10, 14)
    assert torch.allclose(ssim(image, image), torch.zeros_like(image), atol=1e-6)


def test_ssim_matches_plain_windowed_implementation():
    """Random float64 images (and a pair of correlated ones) against ssim_reference."""
    torch.manual_seed(0)
    x = torch.rand(2, 3, 9, 11, dtype=torch.float64)
    for y in (torch.rand(2, 3, 9, 11, dtype=torch.float64), (x + 0.1 * torch.rand_like(x)).clamp(0, 1)):
        expected = ssim_reference(x.numpy(), y.numpy())
        assert np.allclose(ssim(x, y).numpy(), expected, atol=1e-12)


def test_box_mean3_is_the_3x3_window_mean():
    """On a 4x5 ramp a[i, j] = 10 i + j every 3x3 window mean is its centre value (the ramp is linear), so the
    valid output is a[1:3, 1:4]; on random float64 input it matches avg_pool2d(x, 3, 1) to rounding, with any
    leading dimensions."""
    ramp = (10 * torch.arange(4.0)[:, None] + torch.arange(5.0)).double()
    assert torch.allclose(box_mean3(ramp), ramp[1:3, 1:4], atol=1e-12)
    torch.manual_seed(0)
    x = torch.rand(2, 3, 4, 9, 11, dtype=torch.float64)
    pooled = torch.nn.functional.avg_pool2d(x.flatten(0, 1), 3, 1).unflatten(0, (2, 3))
    assert torch.allclose(box_mean3(x), pooled, atol=1e-12)
    # its backward is the adjoint: gradcheck against finite differences
    assert torch.autograd.gradcheck(box_mean3, (torch.rand(2, 5, 6, dtype=torch.float64, requires_grad=True),))


def test_ssim_broadcasts_many_images_against_one_target():
    """S images (S, B, C, H, W) against one target (1, B, C, H, W) give each image's own SSIM map."""
    torch.manual_seed(0)
    images = torch.rand(3, 2, 3, 9, 11, dtype=torch.float64)
    target = torch.rand(1, 2, 3, 9, 11, dtype=torch.float64)
    result = ssim(images, target)
    assert result.shape == images.shape
    for index in range(3):
        assert np.allclose(result[index].numpy(), ssim_reference(images[index].numpy(), target[0].numpy()), atol=1e-12)
    error = photometric_error(images, target)
    assert error.shape == (3, 2, 1, 9, 11)
    assert torch.allclose(error[1], photometric_error(images[1], target[0]), atol=1e-12)


def test_ssim_and_photometric_error_on_constant_images():
    """Constant images a = 0.5 and b = 0.6 have zero variances, so SSIM = (2ab + C1) / (a^2 + b^2 + C1)
    = 0.6001 / 0.6101 and the dissimilarity is (1 - SSIM) / 2; L1 = 0.1. The photometric error is
    0.85 * ssim + 0.15 * 0.1 (channel means of equal channels)."""
    x = torch.full((1, 3, 4, 5), 0.5, dtype=torch.float64)
    y = torch.full((1, 3, 4, 5), 0.6, dtype=torch.float64)
    dissimilarity = (1 - (0.6 + SSIM_C1) / (0.61 + SSIM_C1)) / 2
    assert torch.allclose(ssim(x, y), torch.full_like(x, dissimilarity), atol=1e-12)
    error = photometric_error(x, y)
    assert error.shape == (1, 1, 4, 5)
    assert torch.allclose(error, torch.full_like(error, 0.85 * dissimilarity + 0.15 * 0.1), atol=1e-12)
    assert torch.allclose(photometric_error(x, y, ssim_weight=0.0), torch.full_like(error, 0.1), atol=1e-12)


def test_min_reprojection_hand_numbers():
    """Two sources, three pixels. Reprojection errors [[1, 5, 3], [4, 2, 6]], identity [[0.5, 9, 9], [9, 9, 2.5]].

    * no identity: min over sources [1, 2, 3], mask all ones;
    * automask: min over [identity, reprojection] = [0.5 (identity), 2 (reprojection), 2.5 (identity)],
      mask [0, 1, 0];
    * average (monodepth2's avg_reprojection averages the identity errors too): reprojection mean
      [2.5, 3.5, 4.5] against the identity mean [4.75, 9, 5.75] -> [2.5, 3.5, 4.5], mask [1, 1, 1] (a
      per-source identity would have won pixels 0 and 2 with 0.5 and 2.5); with identity [[1, 9, 2], [2, 1, 4]],
      mean [1.5, 5, 3] -> [1.5, 3.5, 3], mask [0, 1, 0] (per source it would be [1, 1, 2]);
      without identity -> [2.5, 3.5, 4.5].
    """
    reprojection = torch.tensor([[1.0, 5, 3], [4, 2, 6]]).reshape(1, 2, 1, 3)
    identity = torch.tensor([[0.5, 9, 9], [9, 9, 2.5]]).reshape(1, 2, 1, 3)

    loss, mask = min_reprojection(reprojection)
    assert torch.equal(loss.flatten(), torch.tensor([1.0, 2, 3])) and torch.equal(mask, torch.ones(1, 1, 1, 3))
    loss, mask = min_reprojection(reprojection, identity)
    assert torch.equal(loss.flatten(), torch.tensor([0.5, 2, 2.5]))
    assert torch.equal(mask.flatten(), torch.tensor([0.0, 1, 0]))
    loss, mask = min_reprojection(reprojection, identity, average=True)
    assert torch.equal(loss.flatten(), torch.tensor([2.5, 3.5, 4.5]))
    assert torch.equal(mask.flatten(), torch.tensor([1.0, 1, 1]))
    other_identity = torch.tensor([[1.0, 9, 2], [2, 1, 4]]).reshape(1, 2, 1, 3)
    loss, mask = min_reprojection(reprojection, other_identity, average=True)
    assert torch.equal(loss.flatten(), torch.tensor([1.5, 3.5, 3.0]))
    assert torch.equal(mask.flatten(), torch.tensor([0.0, 1, 0]))
    loss, _ = min_reprojection(reprojection, average=True)
    assert torch.equal(loss.flatten(), torch.tensor([2.5, 3.5, 4.5]))


def test_exact_ties_go_to_identity_without_noise():
    """Equal identity and reprojection errors: torch.min takes the first index, an identity one: mask 0."""
    errors = torch.full((1, 2, 3, 3), 0.25)
    loss, mask = min_reprojection(errors, errors.clone())
    assert torch.equal(mask, torch.zeros(1, 1, 3, 3)) and torch.equal(loss, torch.full((1, 1, 3, 3), 0.25))


@pytest.mark.parametrize("sources, expected", [(1, 0.5), (2, 0.25)])
def test_tie_break_noise_fraction(sources: int, expected: float):
    """All errors exactly 0 (static scene, identity pose): a reprojection term wins a pixel iff every noisy
    identity error is > 0, i.e. with probability 1/2^S for S sources (1/2 for one, 1/4 for two). On 20,000
    pixels the fraction's standard deviation is < 0.0036, so 0.02 is over 5 sigma."""
    torch.manual_seed(0)
    zeros = torch.zeros(2, sources, 100, 100)
    loss, mask = min_reprojection(zeros, zeros.clone(), noise_std=1e-5)
    assert abs(mask.mean().item() - expected) < 0.02
    # The loss is the minimum, so never above the zero reprojection error and never below the noise.
    assert loss.max().item() <= 0.0 and loss.min().item() > -1e-3


def test_tie_break_noise_is_seeded_by_global_rng():
    zeros = torch.zeros(1, 2, 16, 16)
    torch.manual_seed(3)
    first = min_reprojection(zeros, zeros.clone(), noise_std=1e-5)
    torch.manual_seed(3)
    second = min_reprojection(zeros, zeros.clone(), noise_std=1e-5)
    torch.manual_seed(4)
    third = min_reprojection(zeros, zeros.clone(), noise_std=1e-5)
    assert torch.equal(first[0], second[0]) and torch.equal(first[1], second[1])
    assert not torch.equal(first[1], third[1])


def test_min_reprojection_bad_identity_shape():
    with pytest.raises(ValueError, match="identity .* does not match"):
        min_reprojection(torch.zeros(1, 2, 4, 4), torch.zeros(1, 2, 4, 5))


def make_batch(batch: int = 2, seed: int = 0) -> dict:
    """Random target and sources at 12x20, K with f = 10 and a centred principal point."""
    generator = torch.Generator().manual_seed(seed)
    K = torch.eye(4).repeat(batch, 1, 1)
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2] = FOCAL, FOCAL, (WIDTH - 1) / 2, (HEIGHT - 1) / 2
    data = {("K", 0): K, ("inv_K", 0): torch.linalg.inv(K)}
    for f in (0, -1, 1):
        data[("color", f, 0)] = torch.rand(batch, 3, HEIGHT, WIDTH, generator=generator)
    return data


def translation_x(tx: float | torch.Tensor, batch: int = 2) -> torch.Tensor:
    """(B, 4, 4) translation along x; differentiable in ``tx`` when it is a tensor."""
    tx = torch.as_tensor(tx, dtype=torch.float32).reshape(1)
    zeros, one = torch.zeros(1), torch.ones(1)
    rows = [
        torch.cat([one, zeros, zeros, tx]),
        torch.cat([zeros, one, zeros, zeros]),
        torch.cat([zeros, zeros, one, zeros]),
        torch.cat([zeros, zeros, zeros, one]),
    ]
    return torch.stack(rows).expand(batch, 4, 4)


def shifted_with_border(image: torch.Tensor, shift: int) -> torch.Tensor:
    """image sampled at column u + shift, clamped to the image (what border padding gives)."""
    columns = (torch.arange(image.shape[-1]) + shift).clamp(0, image.shape[-1] - 1)
    return image[..., columns]


def test_reprojection_loss_known_shift_two_scales():
    """Constant depth Z and a translation tx along x shift samples by f tx / Z pixels: with f = 10, tx = 1,
    scale 0 has Z = 5 (shift 2) and scale 1 has Z = 10 (shift 1). Source -1 is given the identity pose.

    Without automask the loss of a scale is mean(min(pe(source_1 shifted, target), pe(source_-1, target))),
    the shifted image built independently by column indexing; the total is the mean over the two scales.
    With avg_reprojection the min becomes the mean of the two errors."""
    data = make_batch()
    target, src_prev, src_next = data[("color", 0, 0)], data[("color", -1, 0)], data[("color", 1, 0)]
    outputs = {
        ("T", 0, -1): translation_x(0.0),
        ("T", 0, 1): translation_x(1.0),
        ("depth_full", 0, 0): torch.full((2, 1, HEIGHT, WIDTH), 5.0),
        ("depth_full", 0, 1): torch.full((2, 1, HEIGHT, WIDTH), 10.0),
    }
    prev_error = photometric_error(src_prev, target)
    next_errors = [photometric_error(shifted_with_border(src_next, shift), target) for shift in (2, 1)]

    loss = ReprojectionLoss(automask=False, scales=(0, 1))
    expected = sum(torch.minimum(prev_error, e).mean() for e in next_errors) / 2
    assert torch.allclose(loss(data, outputs)["photometric"], expected, atol=1e-5)

    averaged = ReprojectionLoss(automask=False, avg_reprojection=True, scales=(0, 1), weight=3.0)
    expected_avg = 3.0 * sum(((prev_error + e) / 2).mean() for e in next_errors) / 2
    assert torch.allclose(averaged(data, outputs)["photometric"], expected_avg, atol=1e-5)


def test_reprojection_loss_automask_consumes_noise_per_scale():
    """With automask the loss equals min_reprojection of [identity errors, reprojection errors] per scale with
    noise drawn from the same seed in scale order (scale 0 first)."""
    data = make_batch()
    target = data[("color", 0, 0)]
    outputs = {
        ("T", 0, -1): translation_x(1.0),
        ("T", 0, 1): translation_x(1.0),
        ("depth_full", 0, 0): torch.full((2, 1, HEIGHT, WIDTH), 5.0),
        ("depth_full", 0, 1): torch.full((2, 1, HEIGHT, WIDTH), 10.0),
    }
    identity = torch.cat([photometric_error(data[("color", f, 0)], target) for f in (-1, 1)], 1)
    torch.manual_seed(7)
    result = ReprojectionLoss(scales=(0, 1))(data, outputs)
    torch.manual_seed(7)
    expected, masks = [], []
    for shift in (2, 1):
        reprojection = torch.cat(
            [photometric_error(shifted_with_border(data[("color", f, 0)], shift), target) for f in (-1, 1)], 1
        )
        loss_map, mask = min_reprojection(reprojection, identity, noise_std=1e-5)
        expected.append(loss_map.mean())
        masks.append(mask)
    assert torch.allclose(result["photometric"], torch.stack(expected).mean(), atol=1e-5)
    assert torch.equal(result["_automask"], masks[0])
    assert torch.allclose(result["_warped"], shifted_with_border(data[("color", -1, 0)], 2), atol=1e-5)


def test_static_scene_loss_is_zero_and_automask_quarter():
    """Sources equal to the target and identity poses: every identity and reprojection error is ~0, so the
    loss is 0 without automask and within the noise of 0 with it; a reprojection term then wins where both
    noisy identity errors exceed it, about 1/4 of the pixels (S = 2, see test_tie_break_noise_fraction; on
    2 x 32 x 48 pixels 0.05 is over 6 sigma)."""
    torch.manual_seed(0)
    target = torch.rand(2, 3, 32, 48)
    K = torch.eye(4).repeat(2, 1, 1)
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2] = 30.0, 30.0, 23.5, 15.5
    data = {("K", 0): K, ("inv_K", 0): torch.linalg.inv(K)}
    data.update({("color", f, 0): target.clone() for f in (0, -1, 1)})
    outputs = {("T", 0, f): torch.eye(4).repeat(2, 1, 1) for f in (-1, 1)}
    outputs.update({("depth_full", 0, s): torch.rand(2, 1, 32, 48) * 10 + 1 for s in range(4)})
    assert ReprojectionLoss(automask=False)(data, outputs)["photometric"].abs().item() < 1e-6
    result = ReprojectionLoss()(data, outputs)
    assert result["photometric"].abs().item() < 1e-4
    assert abs(result["_automask"].mean().item() - 0.25) < 0.05


def test_reprojection_loss_gradients_reach_depth_and_pose():
    torch.manual_seed(0)
    data = make_batch()
    depth = (torch.rand(2, 1, HEIGHT, WIDTH) * 5 + 5).requires_grad_()
    tx = torch.tensor(0.3, requires_grad=True)
    outputs = {("T", 0, -1): translation_x(-tx), ("T", 0, 1): translation_x(tx), ("depth_full", 0, 0): depth}
    ReprojectionLoss(scales=(0,))(data, outputs)["photometric"].backward()
    assert depth.grad is not None and torch.isfinite(depth.grad).all() and depth.grad.abs().sum() > 0
    assert tx.grad is not None and torch.isfinite(tx.grad) and tx.grad.abs() > 0


def test_reprojection_loss_registry_and_needs():
    loss = LOSSES.build("monodepth2_photometric", {"weight": 0.5}, where="losses.0", frame_ids=(0, -1, 1), scales=(0,))
    assert isinstance(loss, ReprojectionLoss) and loss.weight == 0.5 and loss.scales == [0]
    assert ReprojectionLoss.needs == frozenset({FULL_RES_DEPTH})


def test_reprojection_loss_errors():
    with pytest.raises(ValueError, match="frame_ids .* no source"):
        ReprojectionLoss(frame_ids=(0,))
    with pytest.raises(ValueError, match="ssim_weight"):
        ReprojectionLoss(ssim_weight=1.5)
    with pytest.raises(ValueError, match="tie_break_noise"):
        ReprojectionLoss(tie_break_noise=-1.0)
    data = make_batch()
    outputs = {("T", 0, f): translation_x(0.0) for f in (-1, 1)}
    outputs[("depth_full", 0, 0)] = torch.ones(2, 1, HEIGHT, WIDTH)
    with pytest.raises(KeyError, match=r"outputs has no key \('depth_full', 0, 1\)"):
        ReprojectionLoss(scales=(0, 1))(data, outputs)
    outputs[("depth_full", 0, 0)] = torch.ones(2, 1, HEIGHT // 2, WIDTH // 2)
    with pytest.raises(ValueError, match=r"depth_full', 0, 0\)\] has size"):
        ReprojectionLoss(scales=(0,))(data, outputs)
    del data[("inv_K", 0)]
    with pytest.raises(KeyError, match=r"batch has no key \('inv_K', 0\)"):
        ReprojectionLoss(scales=(0,))(data, outputs)


def per_pair_reprojection_loss(data: dict, outputs: dict, scales: tuple[int, ...]) -> torch.Tensor:
    """monodepth2's loss written pair by pair, as its trainer computes it: per scale, each source warped on
    its own, its photometric error, then the minimum with the identity errors (noise drawn per scale)."""
    target = data[("color", 0, 0)]
    identity = torch.cat([photometric_error(data[("color", f, 0)], target) for f in (-1, 1)], 1)
    per_scale = []
    for scale in scales:
        errors = []
        for f in (-1, 1):
            warped, _ = warp_image(
                data[("color", f, 0)],
                outputs[("depth_full", 0, scale)],
                outputs[("T", 0, f)],
                data[("K", 0)],
                data[("inv_K", 0)],
                True,
                "border",
            )
            errors.append(photometric_error(warped, target))
        per_scale.append(min_reprojection(torch.cat(errors, 1), identity, noise_std=1e-5)[0].mean())
    return torch.stack(per_scale).mean()


def test_batched_reprojection_loss_equals_the_per_pair_loss():
    """The loss warps every (scale, source) pair in one batched call; on a fixed float64 batch with random
    depths per scale and random poses its value and its gradients with respect to depth and pose equal the
    pair-by-pair computation's (same noise seed)."""
    data = {k: v.double() for k, v in make_batch(seed=3).items()}
    generator = torch.Generator().manual_seed(4)

    def outputs() -> dict:
        result = {
            ("depth_full", 0, s): (4 + 4 * torch.rand(2, 1, HEIGHT, WIDTH, generator=generator)).double()
            for s in range(4)
        }
        for f in (-1, 1):
            pose = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
            pose[:, :3, 3] = 0.3 * f * torch.rand(2, 3, generator=generator)
            result[("T", 0, f)] = pose
        return {k: v.requires_grad_() for k, v in result.items()}

    batched, reference = outputs(), None
    reference = {k: v.detach().clone().requires_grad_() for k, v in batched.items()}
    torch.manual_seed(11)
    loss = ReprojectionLoss()(data, batched)["photometric"]
    torch.manual_seed(11)
    expected = per_pair_reprojection_loss(data, reference, (0, 1, 2, 3))
    assert torch.allclose(loss, expected, rtol=1e-12, atol=0)
    loss.backward()
    expected.backward()
    for key in batched:
        assert torch.allclose(batched[key].grad, reference[key].grad, rtol=1e-9, atol=1e-12), key


def test_automasked_pixels_get_no_photometric_gradient():
    """Why configs/quickstart.yaml turns automasking off: where an unwarped source already matches the target better
    than the warp (the identity term wins the per-pixel minimum), that pixel's depth gets no gradient from the
    photometric loss, so a wrong depth there cannot be corrected by it. With the L1 term alone the gradient at
    every masked pixel is exactly 0; with SSIM, exactly 0 wherever the pixel's whole 5x5 neighbourhood is masked
    (SSIM couples 3x3 windows of the warped image). Without automasking the same pixels get gradient."""
    data = make_batch(seed=5)
    for f in (-1, 1):  # static left half: the unwarped sources equal the target there
        data[("color", f, 0)][..., : WIDTH // 2] = data[("color", 0, 0)][..., : WIDTH // 2]
    for ssim_weight in (0.0, 0.85):
        depth = (4 + 4 * torch.rand(2, 1, HEIGHT, WIDTH, generator=torch.Generator().manual_seed(6))).requires_grad_()
        outputs = {("T", 0, -1): translation_x(-0.4), ("T", 0, 1): translation_x(0.4), ("depth_full", 0, 0): depth}
        result = ReprojectionLoss(scales=(0,), ssim_weight=ssim_weight, tie_break_noise=0.0)(data, outputs)
        result["photometric"].backward()
        masked = result["_automask"] == 0
        if ssim_weight > 0:
            unmasked = torch.nn.functional.max_pool2d((~masked).float(), 5, 1, padding=2) > 0
            masked = masked & ~unmasked
            masked[..., :2, :] = masked[..., -2:, :] = False  # reflection padding at the border
            masked[..., :2] = masked[..., -2:] = False
        assert masked.sum() > 0
        assert torch.all(depth.grad[masked] == 0)
        assert (result["_automask"] == 1).any() and depth.grad.abs().sum() > 0

        plain = depth.detach().clone().requires_grad_()
        outputs[("depth_full", 0, 0)] = plain
        ReprojectionLoss(scales=(0,), ssim_weight=ssim_weight, automask=False)(data, outputs)["photometric"].backward()
        assert (plain.grad[masked] != 0).float().mean() > 0.5
