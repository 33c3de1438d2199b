"""Tests of the vid2depth and Gordon et al. colour augmentations against hand-computed values and colorsys."""

from __future__ import annotations

import colorsys
from pathlib import Path

import pytest
import torch

from plgin_train.data import augment
from plgin_train.data.augment import Augmentation, GordonColorParams, Vid2DepthColorParams
from plgin_train.data.kitti import read_image
from tests.data.test_kitti import FRAME_IDS, SCALES, raw_dataset


def pixel(*rgb: float) -> torch.Tensor:
    """(3, 1, 1) image of one RGB pixel, float64."""
    return torch.tensor(rgb, dtype=torch.float64).reshape(3, 1, 1)


def test_vid2depth_color_by_hand() -> None:
    """x ** gamma * brightness * channel, clipped: 0.25 ** 2 = 0.0625, times 2 and (1, 0.5, 1.2) gives
    (0.125, 0.0625, 0.15); a white pixel gives 2 * channel = (2, 1, 2.4) -> clipped (1, 1, 1)."""
    params = Vid2DepthColorParams(gamma=2.0, brightness=2.0, channel=(1.0, 0.5, 1.2))
    out = augment.apply_color_jitter(pixel(0.25, 0.25, 0.25), params)
    torch.testing.assert_close(out, pixel(0.125, 0.0625, 0.15))
    torch.testing.assert_close(augment.apply_color_jitter(pixel(1.0, 1.0, 1.0), params), pixel(1.0, 1.0, 1.0))


def test_gordon_brightness_and_contrast_by_hand() -> None:
    """Two one-pixel frames, red channel 0.2 and 0.6: + 0.1 -> 0.3 and 0.7, their mean 0.5 (over the whole
    sample, not per frame), contrast 2 -> 0.5 + 2 (x - 0.5) = 0.1 and 0.9. Per-frame means would have left
    each frame unchanged at 0.3 and 0.7."""
    frames = torch.stack([pixel(0.2, 0.2, 0.2), pixel(0.6, 0.6, 0.6)])
    params = GordonColorParams(brightness_delta=0.1, contrast=2.0, saturation=None, hue_delta=None)
    out = augment.apply_color_jitter(frames, params)
    torch.testing.assert_close(out[:, 0, 0, 0], torch.tensor([0.1, 0.9], dtype=torch.float64))


@pytest.mark.parametrize("rgb", [(0.8, 0.4, 0.2), (0.1, 0.5, 0.3), (0.9, 0.85, 0.05), (0.3, 0.3, 0.3)])
@pytest.mark.parametrize("factor", [0.85, 1.15, 3.0])
def test_saturation_matches_colorsys(rgb: tuple[float, float, float], factor: float) -> None:
    """HSV saturation times factor (clipped to 1), hue and value kept: the reference is Python's colorsys
    round trip. By hand for (0.8, 0.4, 0.2): V 0.8, S 0.75, factor 1.15 -> S' 0.8625, ratio 1.15, channels
    0.8 - (0.8 - c) 1.15 = (0.8, 0.34, 0.11)."""
    h, s, v = colorsys.rgb_to_hsv(*rgb)
    expected = colorsys.hsv_to_rgb(h, min(s * factor, 1.0), v)
    params = GordonColorParams(brightness_delta=None, contrast=None, saturation=factor, hue_delta=None)
    torch.testing.assert_close(augment.apply_color_jitter(pixel(*rgb), params), pixel(*expected))
    if rgb == (0.8, 0.4, 0.2) and factor == 1.15:
        torch.testing.assert_close(augment.apply_color_jitter(pixel(*rgb), params), pixel(0.8, 0.34, 0.11))


@pytest.mark.parametrize("delta", [-0.1, 0.05])
def test_hue_matches_colorsys(delta: float) -> None:
    """Hue shifted by delta turns (mod 1), saturation and value kept (colorsys round trip)."""
    rgb = (0.8, 0.4, 0.2)
    h, s, v = colorsys.rgb_to_hsv(*rgb)
    expected = colorsys.hsv_to_rgb((h + delta) % 1.0, s, v)
    params = GordonColorParams(brightness_delta=None, contrast=None, saturation=None, hue_delta=delta)
    torch.testing.assert_close(augment.apply_color_jitter(pixel(*rgb), params), pixel(*expected), atol=1e-6, rtol=0)


def test_sampled_ranges_and_probabilities() -> None:
    """vid2depth: always drawn, every factor inside its range. Gordon: each step applied about half the time
    (400 draws: 200 +- 3 sigma = 170..230), values inside their ranges."""
    generator = torch.Generator().manual_seed(3)
    for _ in range(100):
        draw = augment.sample_augmentation(
            8, 8, flip=False, color_jitter=True, scale_crop=0.0, jitter_style="vid2depth", generator=generator
        ).jitter
        assert isinstance(draw, Vid2DepthColorParams)
        assert 0.8 <= draw.gamma <= 1.2 and 0.5 <= draw.brightness <= 2.0
        assert all(0.8 <= c <= 1.2 for c in draw.channel)
    draws = [augment.sample_gordon_color(generator) for _ in range(400)]
    for name, low, high in (
        ("brightness_delta", -0.1, 0.1),
        ("contrast", 0.85, 1.15),
        ("saturation", 0.85, 1.15),
        ("hue_delta", -0.1, 0.1),
    ):
        values = [getattr(d, name) for d in draws if getattr(d, name) is not None]
        assert 170 <= len(values) <= 230, name
        assert all(low <= v <= high for v in values), name
    with pytest.raises(ValueError, match="unknown jitter_style 'sfm'"):
        augment.sample_augmentation(8, 8, flip=False, color_jitter=True, scale_crop=0.0, jitter_style="sfm")


@pytest.mark.parametrize("style", ["vid2depth", "gordon"])
def test_reader_styles_augment_the_loss_images(synthetic_raw_root: str | Path, style: str) -> None:
    """vid2depth and Gordon et al. augment the frames before resampling and both networks and losses read the
    result: color == color_aug, and scale 0 is the resize of the augmented original frame."""
    root = Path(synthetic_raw_root)
    line = (root / "splits" / "train_files.txt").read_text().split("\n")[3].strip()
    dataset = raw_dataset(root, [line], is_train=True, flip=False, jitter_style=style)
    params = (
        Vid2DepthColorParams(gamma=1.1, brightness=1.5, channel=(0.9, 1.0, 1.1))
        if style == "vid2depth"
        else GordonColorParams(brightness_delta=0.05, contrast=1.1, saturation=0.9, hue_delta=0.02)
    )
    item = dataset.load_item(0, Augmentation(jitter=params))
    plain = dataset.load_item(0, Augmentation())
    folder, frame, side = dataset.samples[0]
    originals = torch.stack([read_image(dataset.image_path(folder, frame + f, side)) for f in FRAME_IDS])
    jittered = augment.apply_color_jitter(originals, params)
    for index, f in enumerate(FRAME_IDS):
        expected = augment.resize_image(jittered[index], dataset.height, dataset.width)
        torch.testing.assert_close(item[("color", f, 0)], expected, atol=1e-6, rtol=0)
        for s in SCALES:
            torch.testing.assert_close(item[("color_aug", f, s)], item[("color", f, s)], rtol=0, atol=0)
            assert not torch.allclose(item[("color", f, s)], plain[("color", f, s)])
