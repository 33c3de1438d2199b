"""monodepth2's colour jitter on the training device: the worker draws it, the trainer applies it batched.

The reference of the distribution is derived by hand from monodepth2's reader (nianticlabs/monodepth2,
datasets/mono_dataset.py): with p = 0.5 a sample is jittered, one draw for all its images, of torchvision's
``ColorJitter`` with brightness, contrast and saturation factors uniform in [0.8, 1.2], a hue shift uniform in
[-0.1, 0.1] turns and the four operations in a uniformly random order.
"""

from __future__ import annotations

import itertools
from collections import Counter

import pytest
import torch

from plgin_train.config import load_config
from plgin_train.data import augment
from plgin_train.data.augment import ColorJitterParams
from plgin_train.trainer import SeededAugmentation, Trainer, add_color_aug, add_pyramid
from tests.test_trainer import tiny_overrides


def _params(factors: torch.Tensor, order: torch.Tensor) -> ColorJitterParams:
    b, c, s, h = factors.tolist()
    return ColorJitterParams(brightness=b, contrast=c, saturation=s, hue=h, order=tuple(order.tolist()))


@pytest.mark.parametrize("batched", [True, False], ids=["batched", "per_sample"])
def test_batched_jitter_equals_the_per_sample_torchvision_jitter(batched: bool):
    """Every order of the four operations (24 samples, 2 frames each) with random factors: the device jitter,
    batched (accelerators) or per sample (CPU), equals ``apply_color_jitter`` (torchvision's functional ops)
    sample by sample; a sample not jittered is returned bit for bit."""
    generator = torch.Generator().manual_seed(0)
    orders = torch.tensor(list(itertools.permutations(range(4))))
    batch = len(orders)
    images = torch.rand(batch, 2, 3, 6, 9, generator=generator)
    images[0, :, :, 0, 0] = 0.5  # a grey pixel (hue undefined)
    low = torch.tensor([0.8, 0.8, 0.8, -0.1])
    factors = low + (torch.tensor([0.4, 0.4, 0.4, 0.2]) * torch.rand(batch, 4, generator=generator))
    applied = torch.ones(batch, dtype=torch.bool)
    applied[5] = False
    out = augment.jitter_color_aug(images, factors, orders, applied, batched=batched)
    for i in range(batch):
        if not applied[i]:
            assert torch.equal(out[i], images[i])
            continue
        expected = augment.apply_color_jitter(images[i], _params(factors[i], orders[i]))
        torch.testing.assert_close(out[i], expected, rtol=0, atol=1e-5, msg=f"order {orders[i].tolist()}")


def test_jitter_draws_follow_monodepth2s_distribution():
    """Over 4,000 seeded items the deferred draws (what the workers ship) have monodepth2's statistics: half
    the samples jittered (binomial sd 0.008), factor means 1 and variances 0.4^2 / 12, hue mean 0 and variance
    0.2^2 / 12 (uniform laws), every operation first in a quarter of the orders and all 24 orders present."""
    generator = torch.Generator().manual_seed(0)
    draws = [
        augment.sample_augmentation(8, 8, flip=True, color_jitter=True, scale_crop=0.0, generator=generator)
        for _ in range(4000)
    ]
    tensors = [augment.color_jitter_tensors(d.jitter) for d in draws]
    applied = torch.stack([t[augment.JITTER_APPLIED] for t in tensors])
    assert abs(applied.float().mean().item() - 0.5) < 0.03
    factors = torch.stack([t[augment.JITTER_FACTORS] for t in tensors])[applied].double()
    orders = torch.stack([t[augment.JITTER_ORDER] for t in tensors])[applied]
    n = len(factors)
    for column, (mean, variance) in enumerate([(1.0, 0.16 / 12)] * 3 + [(0.0, 0.04 / 12)]):
        values = factors[:, column]
        assert abs(values.mean().item() - mean) < 4 * (variance / n) ** 0.5, column
        assert abs(values.var().item() - variance) < 0.1 * variance, column
    first = Counter(orders[:, 0].tolist())
    assert all(abs(first[k] / n - 0.25) < 0.04 for k in range(4)), first
    assert len({tuple(o) for o in orders.tolist()}) == 24
    not_applied = torch.stack([t[augment.JITTER_FACTORS] for t in tensors])[~applied]
    assert torch.equal(not_applied, torch.tensor([1.0, 1.0, 1.0, 0.0]).expand_as(not_applied))


def _expected_two_level_mean(low: float, high: float, steps: int = 400) -> float:
    """Mean output pixel of a grey image, half ``low`` half ``high``, under monodepth2's law, by numerical
    integration. Saturation and hue leave grey pixels unchanged, so only brightness ``v -> min(b v, 1)`` and
    contrast ``v -> clamp(c v + (1 - c) m, 0, 1)`` (``m`` the image mean) act, each first with probability 1/2;
    not jittered (p = 1/2) the mean is (low + high) / 2."""
    grid = 0.8 + 0.4 * (torch.arange(steps, dtype=torch.float64) + 0.5) / steps
    b, c = grid[:, None], grid[None, :]
    lo, hi = torch.tensor(low, dtype=torch.float64), torch.tensor(high, dtype=torch.float64)

    def brightness(v):
        return (b * v).clamp(0, 1)

    def contrast(v1, v2):
        m = (v1 + v2) / 2
        return (c * v1 + (1 - c) * m).clamp(0, 1), (c * v2 + (1 - c) * m).clamp(0, 1)

    first = contrast(brightness(lo), brightness(hi))
    second = tuple(brightness(v) for v in contrast(lo.expand_as(b * c), hi.expand_as(b * c)))
    jittered = 0.5 * (((first[0] + first[1]) / 2).mean() + ((second[0] + second[1]) / 2).mean())
    return float(0.5 * jittered + 0.5 * (low + high) / 2)


def test_jittered_image_statistics_match_the_hand_derived_mean():
    """Images half 0.3 and half 0.9 grey, jittered on the device with 20,000 seeded draws: the mean output
    pixel matches the numerical integral of the formulas (brightness clipping at 1 makes it differ from the
    input mean 0.6), within 4 standard errors."""
    generator = torch.Generator().manual_seed(1)
    count = 20000
    draws = [
        augment.sample_augmentation(2, 2, flip=False, color_jitter=True, scale_crop=0.0, generator=generator)
        for _ in range(count)
    ]
    tensors = [augment.color_jitter_tensors(d.jitter) for d in draws]
    stacked = {k: torch.stack([t[k] for t in tensors]) for k in tensors[0]}
    image = torch.tensor([0.3, 0.9]).view(1, 1, 2).expand(3, 1, 2)
    images = image.expand(count, 3, 1, 2).contiguous()
    out = augment.jitter_color_aug(
        images,
        stacked[augment.JITTER_FACTORS],
        stacked[augment.JITTER_ORDER],
        stacked[augment.JITTER_APPLIED],
        batched=True,
    ).double()
    per_sample = out.mean(dim=(1, 2, 3))
    expected = _expected_two_level_mean(0.3, 0.9)
    error = per_sample.std().item() / count**0.5
    assert abs(per_sample.mean().item() - expected) < 4 * error, (per_sample.mean().item(), expected, error)
    assert abs(expected - 0.6) > 8 * error  # the clipping effect is resolved by the test
    torch.testing.assert_close(out[:, 0], out[:, 1])  # grey stays grey


def test_trainer_jitters_on_the_device_what_the_worker_jittered_before(synthetic_raw_root, tmp_path):
    """The trainer's training items carry the draw instead of ``color_aug`` and ``color`` at scale 0 only; after
    ``add_pyramid`` and ``add_color_aug`` the batch's ``color`` at every scale and its scale-0 ``color_aug`` equal
    the worker-side images of the same seeded items (the dataset without deferral, flipped ones included), and
    other scales' ``color_aug`` are not made."""
    trainer = Trainer(load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "run")), progress=False)
    dataset = trainer.train_set.dataset
    assert dataset.defer_color_jitter
    keys = [(0, i) for i in range(6)]
    items = [trainer.train_set[k] for k in keys]
    assert dataset.defer_pyramid
    assert all(("color_aug", 0, 0) not in item and ("color", 0, 1) not in item for item in items)
    assert any(bool(item[augment.JITTER_APPLIED]) for item in items)
    assert any(bool(item[augment.JITTER_APPLIED]) is False for item in items)
    batch = torch.utils.data.default_collate(items)
    add_pyramid(batch, trainer.cfg.data.frame_ids, dataset.scales)
    add_color_aug(batch, trainer.cfg.data.frame_ids)
    dataset.defer_color_jitter = dataset.defer_pyramid = False
    worker = SeededAugmentation(dataset, trainer.cfg.train.seed)
    flips = 0
    for i, key in enumerate(keys):
        old = worker[key]
        plain = dataset.load_item(key[1], augment.Augmentation())[("color", 0, 0)]
        flips += bool(torch.equal(old[("color", 0, 0)], torch.flip(plain, dims=(-1,))))
        for f in trainer.cfg.data.frame_ids:
            torch.testing.assert_close(batch[("color_aug", f, 0)][i], old[("color_aug", f, 0)], rtol=0, atol=1e-5)
            for s in dataset.scales:
                # scale 0 as the worker made it; the coarser scales resized on the device (a flip commutes)
                tolerance = 0 if s == 0 else 1e-6
                torch.testing.assert_close(batch[("color", f, s)][i], old[("color", f, s)], rtol=0, atol=tolerance)
    assert ("color_aug", 0, 1) not in batch
    assert 0 < flips < len(keys)


@pytest.mark.parametrize("style", ["vid2depth", "gordon"])
def test_styles_that_jitter_the_loss_images_stay_in_the_worker(synthetic_raw_root, tmp_path, style):
    trainer = Trainer(
        load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / style, f"data.jitter_style={style}")),
        progress=False,
    )
    assert not trainer.train_set.dataset.defer_color_jitter
    assert ("color_aug", 0, 0) in trainer.train_set[(0, 0)]
