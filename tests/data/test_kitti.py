"""Tests of the KITTI raw / odometry datasets and of their augmentation (plgin_train.data.kitti, .augment).

The data are the tiny synthetic KITTI-format sets of the session fixtures ``synthetic_raw_root`` /
``synthetic_odom_root`` (tests/conftest.py). Expected intrinsics are computed here from the calibration text
files, parsed by hand, and the augmentations are compared with plain re-implementations.
"""

from __future__ import annotations

import colorsys
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from plgin_train.data import augment
from plgin_train.data.augment import Augmentation, ColorJitterParams, ScaleCrop
from plgin_train.data.build import DATASETS
from plgin_train.data.calib import CalibrationError, velodyne_to_depth_map
from plgin_train.data.kitti import KittiOdomDataset, KittiRawDataset
from plgin_train.data.synthetic import load_dense_depth

HEIGHT, WIDTH = 48, 160  # the fixtures are 64x192: every item is resized (anisotropically)
SCALES = (0, 1, 2, 3)
FRAME_IDS = (0, -1, 1)


# ------------------------------------------------------------------------------------------------------ helpers


def split_lines(root: Path, name: str = "train_files.txt") -> list[str]:
    return [line.strip() for line in (root / "splits" / name).read_text().splitlines() if line.strip()]


def calib_entry(path: Path, key: str) -> np.ndarray:
    """The numbers of the line ``key: ...`` of a KITTI calibration file, parsed by hand."""
    for line in path.read_text().splitlines():
        name, _, values = line.partition(":")
        if name.strip() == key:
            return np.array([float(v) for v in values.split()])
    raise AssertionError(f"{key} not in {path}")


def raw_dataset(root: Path, lines: list[str], **kwargs: object) -> KittiRawDataset:
    options: dict[str, object] = dict(height=HEIGHT, width=WIDTH, frame_ids=FRAME_IDS, scales=SCALES, png=True)
    options.update(kwargs)
    return KittiRawDataset(root=str(root), filenames=lines, **options)


def odom_dataset(root: Path, lines: list[str], **kwargs: object) -> KittiOdomDataset:
    options: dict[str, object] = dict(height=HEIGHT, width=WIDTH, frame_ids=FRAME_IDS, scales=SCALES, png=True)
    options.update(kwargs)
    return KittiOdomDataset(root=str(root), filenames=lines, **options)


def lines_with_neighbours(root: Path, lines: list[str], layout: str) -> list[str]:
    """Split lines whose every frame of FRAME_IDS exists (the fixture's splits may reach the drive ends)."""
    kept = []
    for line in lines:
        folder, frame, side = line.split()
        paths = [image_file(root, layout, folder, int(frame) + f, side) for f in FRAME_IDS]
        if all(p.is_file() for p in paths):
            kept.append(line)
    return kept


def image_file(root: Path, layout: str, folder: str, frame: int, side: str) -> Path:
    if layout == "raw":
        return root / folder / f"image_0{2 if side == 'l' else 3}" / "data" / f"{frame:010d}.png"
    return root / "sequences" / f"{int(folder):02d}" / f"image_{2 if side == 'l' else 3}" / f"{frame:06d}.png"


@pytest.fixture(scope="module")
def raw_root(synthetic_raw_root: str | Path) -> Path:
    return Path(synthetic_raw_root)


@pytest.fixture(scope="module")
def odom_root(synthetic_odom_root: str | Path) -> Path:
    return Path(synthetic_odom_root)


@pytest.fixture(scope="module")
def raw_lines(raw_root: Path) -> list[str]:
    lines = lines_with_neighbours(raw_root, split_lines(raw_root), "raw")
    assert {line.split()[2] for line in lines} == {"l", "r"}, "the fixture's split should use both cameras"
    return lines


# -------------------------------------------------------------------------------------------------- raw: shapes


def test_registered() -> None:
    assert DATASETS.get("kitti_raw") is KittiRawDataset
    assert DATASETS.get("kitti_odom") is KittiOdomDataset


def test_raw_item_shapes(raw_root: Path, raw_lines: list[str]) -> None:
    """Every key of the schema with its documented shape; the source images are resized (their size differs)."""
    dataset = raw_dataset(raw_root, raw_lines, load_depth=True)
    folder, frame, side = raw_lines[0].split()
    source = Image.open(image_file(raw_root, "raw", folder, int(frame), side))
    assert source.size != (WIDTH, HEIGHT)
    item = dataset[0]
    expected_keys = {"index", "depth_gt"}
    for s in SCALES:
        expected_keys |= {("K", s), ("inv_K", s)}
        assert item[("K", s)].shape == (4, 4) and item[("K", s)].dtype == torch.float32
        torch.testing.assert_close(item[("K", s)] @ item[("inv_K", s)], torch.eye(4), atol=1e-5, rtol=0)
        for f in FRAME_IDS:
            expected_keys |= {("color", f, s), ("color_aug", f, s)}
            for key in ("color", "color_aug"):
                image = item[(key, f, s)]
                assert image.shape == (3, HEIGHT >> s, WIDTH >> s) and image.dtype == torch.float32
                assert 0 <= float(image.min()) and float(image.max()) <= 1
    assert set(item) == expected_keys
    assert item["index"].dtype == torch.int64 and int(item["index"]) == 0
    width_gt, height_gt = calib_entry(raw_root / folder.split("/")[0] / "calib_cam_to_cam.txt", "S_rect_02")
    assert item["depth_gt"].shape == (1, int(height_gt), int(width_gt))
    assert len(dataset) == len(raw_lines)


def test_raw_colour_is_resized_source(raw_root: Path, raw_lines: list[str]) -> None:
    """Scale 0 is the antialiased bilinear resize of the source file; scale s the resize of scale 0."""
    dataset = raw_dataset(raw_root, raw_lines[:1])
    item = dataset[0]
    folder, frame, side = raw_lines[0].split()
    array = np.asarray(Image.open(image_file(raw_root, "raw", folder, int(frame) + 1, side)).convert("RGB"))
    source = torch.from_numpy(array.copy()).permute(2, 0, 1).float()[None] / 255
    full = torch.nn.functional.interpolate(source, (HEIGHT, WIDTH), mode="bilinear", antialias=True)[0]
    torch.testing.assert_close(item[("color", 1, 0)], full)
    quarter = torch.nn.functional.interpolate(full[None], (HEIGHT // 4, WIDTH // 4), mode="bilinear", antialias=True)
    torch.testing.assert_close(item[("color", 1, 2)], quarter[0])


# ---------------------------------------------------------------------------------------------- raw: intrinsics


def calibration_variant(raw_root: Path, tmp_path: Path, date: str, key: str, values: np.ndarray) -> Path:
    """A raw root whose ``<date>/calib_cam_to_cam.txt`` has ``key`` replaced by ``values``; the other date
    folder entries (drives) are symbolic links to the fixture's (read only)."""
    root = tmp_path / "raw_variant"
    for entry in raw_root.iterdir():
        if entry.name != date:
            (root / entry.name).parent.mkdir(parents=True, exist_ok=True)
            (root / entry.name).symlink_to(entry)
    (root / date).mkdir(parents=True)
    for entry in (raw_root / date).iterdir():
        if entry.is_dir():
            (root / date / entry.name).symlink_to(entry)
        else:
            shutil.copy(entry, root / date / entry.name)
    calib_path = root / date / "calib_cam_to_cam.txt"
    lines = calib_path.read_text().splitlines()
    new_line = f"{key}: " + " ".join(f"{v:.12e}" for v in values)
    replaced = [new_line if line.startswith(f"{key}:") else line for line in lines]
    assert replaced != lines
    calib_path.write_text("\n".join(replaced) + "\n")
    return root


@pytest.mark.parametrize("side", ["l", "r"])
def test_raw_intrinsics_from_calibration(raw_root: Path, raw_lines: list[str], side: str, tmp_path: Path) -> None:
    """K(s) from P_rect_02 (l) / P_rect_03 (r) of the date's calib_cam_to_cam.txt, by hand.

    The fixture's rectified cameras share one 3x3 K (like KITTI's), so P_rect_03 is first given a distinct K
    (fx * 1.05, cx + 3.3, cy - 2.1) in a copy of the calibration: reading P_rect_02 for an ``r`` line fails.
    monodepth2 convention: fx(s) = fx * (W / W_rect) / 2^s, cx(s) = cx * (W / W_rect) / 2^s (same with H for
    row 1). pixel_centre convention: cx(s) = (cx + 0.5) * (W / W_rect) / 2^s - 0.5.
    """
    line = next(line for line in raw_lines if line.split()[2] == side)
    date = line.split()[0].split("/")[0]
    p_rect_03 = calib_entry(raw_root / date / "calib_cam_to_cam.txt", "P_rect_03").reshape(3, 4)
    p_rect_03[0, 0] *= 1.05
    p_rect_03[0, 2] += 3.3
    p_rect_03[1, 2] -= 2.1
    root = calibration_variant(raw_root, tmp_path, date, "P_rect_03", p_rect_03.reshape(-1))
    calib_path = root / date / "calib_cam_to_cam.txt"
    cam = 2 if side == "l" else 3
    p_rect = calib_entry(calib_path, f"P_rect_0{cam}").reshape(3, 4)
    assert not np.allclose(p_rect[:, :3], calib_entry(calib_path, f"P_rect_0{5 - cam}").reshape(3, 4)[:, :3])
    width_rect, height_rect = calib_entry(calib_path, f"S_rect_0{cam}")
    fx, fy, cx, cy = p_rect[0, 0], p_rect[1, 1], p_rect[0, 2], p_rect[1, 2]
    rx, ry = WIDTH / width_rect, HEIGHT / height_rect
    for convention in ("monodepth2", "pixel_centre"):
        item = raw_dataset(root, [line], intrinsics_convention=convention)[0]
        for s in SCALES:
            d = 2.0**s
            if convention == "monodepth2":
                ex, ey = cx * rx / d, cy * ry / d
            else:
                ex, ey = (cx + 0.5) * rx / d - 0.5, (cy + 0.5) * ry / d - 0.5
            expected = torch.tensor(
                [[fx * rx / d, 0, ex, 0], [0, fy * ry / d, ey, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=torch.float32
            )
            torch.testing.assert_close(item[("K", s)], expected, atol=1e-4, rtol=1e-6)
            torch.testing.assert_close(item[("inv_K", s)], torch.linalg.inv(expected), atol=1e-6, rtol=1e-5)


def test_raw_right_camera_reads_image_03(raw_root: Path, raw_lines: list[str]) -> None:
    """An ``r`` line reads image_03 (compared with the resized file) and the l/r images differ."""
    line = next(line for line in raw_lines if line.split()[2] == "r")
    folder, frame, _ = line.split()
    right = raw_dataset(raw_root, [line], frame_ids=(0,), scales=(0,))[0][("color", 0, 0)]
    left = raw_dataset(raw_root, [f"{folder} {frame} l"], frame_ids=(0,), scales=(0,))[0][("color", 0, 0)]
    array = np.asarray(Image.open(raw_root / folder / "image_03" / "data" / f"{int(frame):010d}.png").convert("RGB"))
    source = torch.from_numpy(array.copy()).permute(2, 0, 1).float()[None] / 255
    expected = torch.nn.functional.interpolate(source, (HEIGHT, WIDTH), mode="bilinear", antialias=True)[0]
    torch.testing.assert_close(right, expected)
    assert not torch.allclose(left, right)


# ---------------------------------------------------------------------------------------------- raw: augmentation


@pytest.mark.parametrize("convention", ["monodepth2", "pixel_centre"])
def test_flip_mirrors_images_depth_and_principal_point(raw_root: Path, raw_lines: list[str], convention: str) -> None:
    """A forced flip equals torch.flip of every image and of depth_gt; K keeps its focal lengths and cy,
    cx -> W_s - cx (monodepth2) or W_s - 1 - cx (pixel_centre) at every scale, W_s = WIDTH / 2^s."""
    dataset = raw_dataset(raw_root, raw_lines[:2], load_depth=True, intrinsics_convention=convention)
    plain = dataset.load_item(1, Augmentation())
    flipped = dataset.load_item(1, Augmentation(flip=True))
    for s in SCALES:
        for f in FRAME_IDS:
            for key in ("color", "color_aug"):
                expected_image = torch.flip(plain[(key, f, s)], dims=(-1,))
                torch.testing.assert_close(flipped[(key, f, s)], expected_image, rtol=0, atol=0)
        width_s = WIDTH >> s
        expected = plain[("K", s)].clone()
        expected[0, 2] = (width_s if convention == "monodepth2" else width_s - 1) - plain[("K", s)][0, 2]
        torch.testing.assert_close(flipped[("K", s)], expected, atol=1e-5, rtol=0)
    torch.testing.assert_close(flipped["depth_gt"], torch.flip(plain["depth_gt"], dims=(-1,)), rtol=0, atol=0)


def plain_jitter(image: torch.Tensor, params: ColorJitterParams) -> torch.Tensor:
    """Independent colour jitter: brightness b*x; contrast c*x + (1-c)*mean(grey); saturation s*x + (1-s)*grey
    (grey = 0.2989 R + 0.587 G + 0.114 B), each clamped to [0, 1]; hue shifted by colorsys' HSV per pixel."""

    def grey(x: torch.Tensor) -> torch.Tensor:
        return (0.2989 * x[0] + 0.587 * x[1] + 0.114 * x[2])[None]

    def hue(x: torch.Tensor) -> torch.Tensor:
        out = x.clone()
        for i in range(x.shape[1]):
            for j in range(x.shape[2]):
                h, s, v = colorsys.rgb_to_hsv(*x[:, i, j].tolist())
                out[:, i, j] = torch.tensor(colorsys.hsv_to_rgb((h + params.hue) % 1.0, s, v))
        return out

    operations = [
        lambda x: (params.brightness * x).clamp(0, 1),
        lambda x: (params.contrast * x + (1 - params.contrast) * grey(x).mean()).clamp(0, 1),
        lambda x: (params.saturation * x + (1 - params.saturation) * grey(x)).clamp(0, 1),
        hue,
    ]
    for index in params.order:
        image = operations[index](image)
    return image


def test_apply_color_jitter_matches_plain_formulas() -> None:
    """apply_color_jitter equals the plain implementation above, for two orders of the operations."""
    generator = torch.Generator().manual_seed(3)
    image = torch.rand(3, 5, 7, generator=generator)
    for order in [(0, 1, 2, 3), (3, 2, 0, 1)]:
        params = ColorJitterParams(brightness=1.15, contrast=0.85, saturation=1.1, hue=0.07, order=order)
        expected = plain_jitter(image, params)
        torch.testing.assert_close(augment.apply_color_jitter(image, params), expected, atol=2e-5, rtol=0)


def test_sampled_jitter_ranges() -> None:
    """Factors stay in monodepth2's ranges and the order is a permutation of the four operations."""
    generator = torch.Generator().manual_seed(0)
    draws = [augment.sample_color_jitter(generator=generator) for _ in range(200)]
    for params in draws:
        assert 0.8 <= params.brightness <= 1.2 and 0.8 <= params.contrast <= 1.2
        assert 0.8 <= params.saturation <= 1.2 and -0.1 <= params.hue <= 0.1
        assert sorted(params.order) == [0, 1, 2, 3]
    assert min(p.hue for p in draws) < -0.09 and max(p.hue for p in draws) > 0.09


def test_one_jitter_draw_for_all_frames_and_scales(raw_root: Path, raw_lines: list[str]) -> None:
    """With a seeded draw, __getitem__ equals load_item with the sampled augmentation; every color_aug(f, s) is
    the jitter of color(f, s) with those same factors, and color is the un-augmented image."""
    dataset = raw_dataset(raw_root, raw_lines[:1], is_train=True, flip=False)
    plain = dataset.load_item(0, Augmentation())
    jittered_seen = 0
    for seed in range(8):
        torch.manual_seed(seed)
        augmentation = dataset.sample_augmentation()
        torch.manual_seed(seed)
        item = dataset[0]
        if augmentation.jitter is None:
            for key, value in item.items():
                torch.testing.assert_close(value, plain[key], rtol=0, atol=0)
            continue
        jittered_seen += 1
        for s in SCALES:
            for f in FRAME_IDS:
                torch.testing.assert_close(item[("color", f, s)], plain[("color", f, s)], rtol=0, atol=0)
                expected = augment.apply_color_jitter(plain[("color", f, s)], augmentation.jitter)
                torch.testing.assert_close(item[("color_aug", f, s)], expected, atol=1e-6, rtol=0)
                assert not torch.allclose(item[("color_aug", f, s)], item[("color", f, s)])
    assert 0 < jittered_seen < 8


def test_no_augmentation_when_not_training(raw_root: Path, raw_lines: list[str]) -> None:
    """is_train=False: whatever the seed, color_aug == color and the item equals load_item without augmentation;
    is_train=True: over the same seeds both flipped and unflipped, jittered and plain items occur."""
    evaluation = raw_dataset(raw_root, raw_lines[:1])
    reference = evaluation.load_item(0, Augmentation())
    for seed in range(6):
        torch.manual_seed(seed)
        item = evaluation[0]
        for key, value in item.items():
            torch.testing.assert_close(value, reference[key], rtol=0, atol=0)
        for s in SCALES:
            for f in FRAME_IDS:
                torch.testing.assert_close(item[("color_aug", f, s)], item[("color", f, s)], rtol=0, atol=0)
    training = raw_dataset(raw_root, raw_lines[:1], is_train=True)
    draws = []
    for seed in range(20):
        torch.manual_seed(seed)
        draws.append(training.sample_augmentation())
    assert {a.flip for a in draws} == {True, False}
    assert {a.jitter is None for a in draws} == {True, False}
    assert all(a.scale_crop is None for a in draws)


def test_sampled_augmentation_is_reproducible(raw_root: Path, raw_lines: list[str]) -> None:
    """The same torch seed gives the same training item (the trainer's seed makes loading deterministic)."""
    dataset = raw_dataset(raw_root, raw_lines[:1], is_train=True, scale_crop=0.15)
    torch.manual_seed(11)
    first = dataset[0]
    torch.manual_seed(11)
    second = dataset[0]
    for key, value in first.items():
        torch.testing.assert_close(second[key], value, rtol=0, atol=0)


@pytest.mark.parametrize("convention", ["monodepth2", "pixel_centre"])
def test_scale_crop_intrinsics_analytic(raw_root: Path, raw_lines: list[str], convention: str) -> None:
    """Scale-crop to (up_h, up_w) then crop at (top, left): f' = f * up / size_rect; the principal point is
    scaled like the image (plain or pixel-centre rule), then shifted by (left, top); scales divide by 2^s; the
    image at scale 0 is the crop of the source resized to (up_h, up_w)."""
    line = raw_lines[0]
    folder, frame, side = line.split()
    dataset = raw_dataset(raw_root, [line], is_train=True, scale_crop=0.2, intrinsics_convention=convention)
    crop = ScaleCrop(up_height=74, up_width=221, top=7, left=20, height=HEIGHT, width=WIDTH)
    item = dataset.load_item(0, Augmentation(scale_crop=crop))
    calib_path = raw_root / folder.split("/")[0] / "calib_cam_to_cam.txt"
    p_rect = calib_entry(calib_path, f"P_rect_0{2 if side == 'l' else 3}").reshape(3, 4)
    width_rect, height_rect = calib_entry(calib_path, "S_rect_02")
    rx, ry = 221 / width_rect, 74 / height_rect
    cx, cy = p_rect[0, 2], p_rect[1, 2]
    if convention == "monodepth2":
        cx_up, cy_up = cx * rx, cy * ry
    else:
        cx_up, cy_up = (cx + 0.5) * rx - 0.5, (cy + 0.5) * ry - 0.5
    for s in SCALES:
        d = 2.0**s
        fx, fy = p_rect[0, 0] * rx / d, p_rect[1, 1] * ry / d
        if convention == "monodepth2":
            ex, ey = (cx_up - 20) / d, (cy_up - 7) / d
        else:
            ex, ey = (cx_up - 20 + 0.5) / d - 0.5, (cy_up - 7 + 0.5) / d - 0.5
        K = item[("K", s)]
        expected = torch.tensor([[fx, 0, ex], [0, fy, ey]], dtype=torch.float32)
        torch.testing.assert_close(K[:2, :3], expected, atol=1e-4, rtol=1e-6)
    array = np.asarray(Image.open(image_file(raw_root, "raw", folder, int(frame), side)).convert("RGB"))
    source = torch.from_numpy(array.copy()).permute(2, 0, 1).float()[None] / 255
    up = torch.nn.functional.interpolate(source, (74, 221), mode="bilinear", antialias=True)[0]
    torch.testing.assert_close(item[("color", 0, 0)], up[:, 7 : 7 + HEIGHT, 20 : 20 + WIDTH])


def test_sample_scale_crop_bounds() -> None:
    """Each factor in [1, 1 + extra] and a crop inside the upscaled image; the two axes are drawn independently
    (as both Zhou et al. references do), so their ratios spread over the whole range: with independent
    uniform factors the mean |f_x - f_y| is extra / 3 = 0.05, while one shared factor would give ~0."""
    generator = torch.Generator().manual_seed(5)
    gaps = []
    for _ in range(200):
        crop = augment.sample_scale_crop(HEIGHT, WIDTH, 0.15, generator)
        assert HEIGHT <= crop.up_height <= round(HEIGHT * 1.15) and WIDTH <= crop.up_width <= round(WIDTH * 1.15)
        assert 0 <= crop.top <= crop.up_height - HEIGHT and 0 <= crop.left <= crop.up_width - WIDTH
        gaps.append(abs(crop.up_height / HEIGHT - crop.up_width / WIDTH))
    assert 0.04 < sum(gaps) / len(gaps) < 0.06


def blob_centroid(image: torch.Tensor) -> tuple[float, float]:
    """Intensity-weighted (u, v) centroid of the first channel, pixel centres at integer coordinates."""
    weights = image[0].double()
    v, u = torch.meshgrid(torch.arange(weights.shape[0]), torch.arange(weights.shape[1]), indexing="ij")
    return float((weights * u).sum() / weights.sum()), float((weights * v).sum() / weights.sum())


def test_scale_crop_and_flip_move_content_where_k_projects(
    raw_root: Path, raw_lines: list[str], tmp_path: Path
) -> None:
    """A Gaussian blob is put in the target image and X = K_rect^-1 [u, v, 1] is the ray through its centroid
    (u, v) in the source image; a flip mirrors the scene, X -> (-X_x, X_y, X_z). Projected with the item's K(0),
    the ray lands on the blob's centroid in the scale-cropped (and flipped) image within 0.01 px with the
    pixel_centre convention. With the monodepth2 convention K is off by the documented amounts: cx' - cx_exact
    = 0.5 (1 - r) after a resize by r (r = up / rect size; the crop shift adds nothing), and after a flip
    (W - cx instead of W - 1 - cx) 1 - 0.5 (1 - r) = 0.5 (1 + r); cy is off by 0.5 (1 - r_y)."""
    line = raw_lines[0]
    folder, frame, side = line.split()
    root = tmp_path / "raw"
    shutil.copytree(raw_root, root)
    path = image_file(root, "raw", folder, int(frame), side)
    width_src, height_src = Image.open(path).size
    v, u = np.mgrid[0:height_src, 0:width_src]
    sigma = 0.06 * height_src  # small enough that the crop never cuts its tails
    blob = np.exp(-((u - 0.55 * width_src) ** 2 + (v - 0.45 * height_src) ** 2) / (2 * sigma**2))
    Image.fromarray(np.repeat((blob * 255).round().astype(np.uint8)[..., None], 3, axis=2)).save(path)
    source = torch.from_numpy(np.asarray(Image.open(path).convert("RGB")).copy()).permute(2, 0, 1).float() / 255
    u_src, v_src = blob_centroid(source)

    calib_path = root / folder.split("/")[0] / "calib_cam_to_cam.txt"
    k_rect = calib_entry(calib_path, f"P_rect_0{2 if side == 'l' else 3}").reshape(3, 4)[:, :3]
    width_rect, height_rect = calib_entry(calib_path, "S_rect_02")
    assert (width_src, height_src) == (width_rect, height_rect), "fixture images should be at S_rect size"
    ray = np.linalg.solve(k_rect, np.array([u_src, v_src, 1.0]))
    crop = ScaleCrop(up_height=72, up_width=216, top=5, left=13, height=HEIGHT, width=WIDTH)
    rx, ry = 216 / width_rect, 72 / height_rect
    for flip in (False, True):
        for convention in ("pixel_centre", "monodepth2"):
            dataset = raw_dataset(root, [line], is_train=True, scale_crop=0.2, intrinsics_convention=convention)
            item = dataset.load_item(0, Augmentation(flip=flip, scale_crop=crop))
            mirrored = ray * np.array([-1.0 if flip else 1.0, 1.0, 1.0])
            projected = item[("K", 0)][:3, :3].double().numpy() @ mirrored
            u_k, v_k = projected[:2] / projected[2]
            u_img, v_img = blob_centroid(item[("color", 0, 0)])
            if convention == "pixel_centre":
                offset_u, offset_v = 0.0, 0.0
            else:
                offset_u, offset_v = (0.5 * (1 + rx) if flip else 0.5 * (1 - rx)), 0.5 * (1 - ry)
            assert u_k - u_img == pytest.approx(offset_u, abs=0.01), (flip, convention)
            assert v_k - v_img == pytest.approx(offset_v, abs=0.01), (flip, convention)


# -------------------------------------------------------------------------------------------------- raw: depth


def test_depth_gt_from_velodyne(raw_root: Path, raw_lines: list[str]) -> None:
    """depth_gt is the target frame's scan projected into the line's camera (cam 3 for r), equal to
    calib.velodyne_to_depth_map with that camera; its returns agree with the generator's dense z-depth of
    that camera (camera_z, plain rounding: a point lands up to half a pixel from the centre it is compared with; the
    median relative error here must stay under 2 %), and they are many and between 0.5 m and 80 m."""
    for side in ("l", "r"):
        line = next(line for line in raw_lines if line.split()[2] == side)
        folder, frame, _ = line.split()
        item = raw_dataset(raw_root, [line], load_depth=True)[0]
        date_dir = raw_root / folder.split("/")[0]
        scan = raw_root / folder / "velodyne_points" / "data" / f"{int(frame):010d}.bin"
        expected = velodyne_to_depth_map(date_dir, scan, cam=2 if side == "l" else 3)
        torch.testing.assert_close(item["depth_gt"], torch.from_numpy(expected)[None], rtol=0, atol=0)
        depth = item["depth_gt"][0].numpy()
        valid = depth > 0
        assert valid.sum() > 100
        assert 0.5 < depth[valid].min() and depth[valid].max() <= 80.5
        dense = load_dense_depth(raw_root, folder, int(frame), side)
        both = valid & (dense > 0)
        assert both.sum() > 0.9 * valid.sum()
        assert np.median(np.abs(depth[both] - dense[both]) / dense[both]) < 0.02


def test_depth_with_scale_crop_in_training_is_rejected(raw_root: Path, raw_lines: list[str]) -> None:
    with pytest.raises(ValueError, match="load_depth with scale_crop"):
        raw_dataset(raw_root, raw_lines[:1], load_depth=True, is_train=True, scale_crop=0.1)


# ----------------------------------------------------------------------------------------------------- errors


def test_missing_neighbour_is_reported(raw_root: Path, raw_lines: list[str], tmp_path: Path) -> None:
    """Deleting one frame file breaks every line that uses it as target or neighbour: the error gives that
    count (computed here from the split), the total number of lines and the deleted path."""
    root = tmp_path / "raw"
    shutil.copytree(raw_root, root)
    folder, frame, side = raw_lines[0].split()
    deleted = image_file(root, "raw", folder, int(frame) + 1, side)
    deleted.unlink()
    broken = sum(
        1
        for line in raw_lines
        if line.split()[0] == folder
        and line.split()[2] == side
        and any(int(line.split()[1]) + f == int(frame) + 1 for f in FRAME_IDS)
    )
    message = rf"^{broken} of {len(raw_lines)} split lines reference missing files .*{re.escape(str(deleted))}"
    with pytest.raises(FileNotFoundError, match=message):
        raw_dataset(root, raw_lines)
    unchecked = raw_dataset(root, raw_lines, check_files=False)
    with pytest.raises(FileNotFoundError, match=re.escape(str(deleted))):
        unchecked[0]


def test_missing_velodyne_scan_is_reported(raw_root: Path, raw_lines: list[str], tmp_path: Path) -> None:
    root = tmp_path / "raw"
    shutil.copytree(raw_root, root)
    folder, frame, _ = raw_lines[0].split()
    scan = root / folder / "velodyne_points" / "data" / f"{int(frame):010d}.bin"
    scan.unlink()
    raw_dataset(root, raw_lines)
    with pytest.raises(FileNotFoundError, match=re.escape(str(scan))):
        raw_dataset(root, raw_lines, load_depth=True)


def test_missing_calibration_names_its_file(raw_root: Path, raw_lines: list[str], tmp_path: Path) -> None:
    root = tmp_path / "raw"
    shutil.copytree(raw_root, root)
    calib_path = root / raw_lines[0].split()[0].split("/")[0] / "calib_cam_to_cam.txt"
    calib_path.unlink()
    with pytest.raises(CalibrationError, match=re.escape(str(calib_path))):
        raw_dataset(root, raw_lines)


def test_corrupt_image_names_its_file(raw_root: Path, raw_lines: list[str], tmp_path: Path) -> None:
    root = tmp_path / "raw"
    shutil.copytree(raw_root, root)
    folder, frame, side = raw_lines[0].split()
    path = image_file(root, "raw", folder, int(frame), side)
    path.write_bytes(b"\x89PNG\r\n\x1a\n this is not an image")
    dataset = raw_dataset(root, raw_lines[:1])
    with pytest.raises(OSError, match=rf"^cannot read image {re.escape(str(path))}"):
        dataset[0]
    truncated = image_file(root, "raw", folder, int(frame) + 1, side)
    truncated.write_bytes(image_file(raw_root, "raw", folder, int(frame) + 1, side).read_bytes()[:200])
    dataset = raw_dataset(root, [f"{folder} {int(frame) + 1} {side}"], frame_ids=(0,))
    with pytest.raises(OSError, match=rf"^cannot read image {re.escape(str(truncated))}"):
        dataset[0]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"frame_ids": (-1, 1)}, "must contain 0"),
        ({"height": 60}, "divisible by 2 \\*\\* max\\(scales\\) = 8"),
        ({"scale_crop": -0.1}, "scale_crop must be >= 0"),
        ({"depth_source": "lidar"}, "unknown depth_source 'lidar'"),
        ({"depth_rounding": "floor"}, "unknown depth_rounding 'floor'"),
        ({"intrinsics_convention": "centre"}, "unknown intrinsics_convention 'centre'"),
        ({"filenames": []}, "filenames is empty"),
        ({"filenames": ["2011_09_26_drive_0001_sync 5 l"]}, "malformed kitti_raw split line"),
        ({"filenames": ["a/b 5 l", "a/b 5 x"]}, "split line 2: .*side must be .l. or .r."),
    ],
)
def test_bad_arguments(raw_root: Path, raw_lines: list[str], kwargs: dict[str, object], match: str) -> None:
    options: dict[str, object] = {"filenames": raw_lines[:1], **kwargs}
    lines = options.pop("filenames")
    with pytest.raises(ValueError, match=match):
        raw_dataset(raw_root, lines, **options)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------------------ odometry


@pytest.fixture(scope="module")
def odom_lines(odom_root: Path) -> list[str]:
    lines = lines_with_neighbours(odom_root, split_lines(odom_root), "odom")
    assert lines, "the odometry fixture's train split should have lines with both neighbours"
    return lines


def test_odom_shapes_intrinsics_and_poses(odom_root: Path, odom_lines: list[str]) -> None:
    """Shapes of every key; K(s) = P2 (l) or P3 (r) of sequences/NN/calib.txt scaled by WIDTH / image width and
    HEIGHT / image height (the odometry calibration refers to the image size), divided by 2^s; pose_gt(f) is
    line frame+f of poses/NN.txt as a 4x4 matrix."""
    line = odom_lines[0]
    sequence, frame, side = line.split()
    folder = f"{int(sequence):02d}"
    dataset = odom_dataset(odom_root, [line])
    item = dataset[0]
    width_src, height_src = Image.open(image_file(odom_root, "odom", sequence, int(frame), side)).size
    assert (width_src, height_src) != (WIDTH, HEIGHT)
    projection = calib_entry(odom_root / "sequences" / folder / "calib.txt", "P2" if side == "l" else "P3")
    projection = projection.reshape(3, 4)
    rx, ry = WIDTH / width_src, HEIGHT / height_src
    for s in SCALES:
        d = 2.0**s
        expected = torch.eye(4)
        expected[0, :3] = torch.tensor(projection[0, :3] * rx / d)
        expected[1, :3] = torch.tensor(projection[1, :3] * ry / d)
        torch.testing.assert_close(item[("K", s)], expected, atol=1e-4, rtol=1e-6)
        for f in FRAME_IDS:
            assert item[("color", f, s)].shape == (3, HEIGHT >> s, WIDTH >> s)
            assert item[("color_aug", f, s)].shape == (3, HEIGHT >> s, WIDTH >> s)
    poses = np.loadtxt(odom_root / "poses" / f"{folder}.txt")
    for f in FRAME_IDS:
        expected_pose = np.eye(4)
        expected_pose[:3] = poses[int(frame) + f].reshape(3, 4)
        assert item[("pose_gt", f)].shape == (4, 4)
        torch.testing.assert_close(item[("pose_gt", f)], torch.tensor(expected_pose, dtype=torch.float32))
    assert "depth_gt" not in item


def test_odom_flip_mirrors_poses(odom_root: Path, odom_lines: list[str]) -> None:
    """In the mirrored world (x -> -x) the pose [R | t] becomes S [R | t] S, S = diag(-1, 1, 1, 1): t_x and the
    entries R_xy, R_xz, R_yx, R_zx change sign."""
    dataset = odom_dataset(odom_root, odom_lines[:1])
    plain = dataset.load_item(0, Augmentation())
    flipped = dataset.load_item(0, Augmentation(flip=True))
    sign = torch.tensor([[1.0, -1, -1, -1], [-1, 1, 1, 1], [-1, 1, 1, 1], [1, 1, 1, 1]])
    for f in FRAME_IDS:
        torch.testing.assert_close(flipped[("pose_gt", f)], plain[("pose_gt", f)] * sign)


def test_odom_without_poses_and_errors(odom_root: Path, odom_lines: list[str], tmp_path: Path) -> None:
    """Without poses/NN.txt there is no pose_gt; load_depth is refused; a missing calib.txt is named."""
    root = tmp_path / "odom"
    shutil.copytree(odom_root, root)
    folder = f"{int(odom_lines[0].split()[0]):02d}"
    (root / "poses" / f"{folder}.txt").unlink()
    item = odom_dataset(root, odom_lines[:1])[0]
    assert not any(isinstance(key, tuple) and key[0] == "pose_gt" for key in item)
    with pytest.raises(ValueError, match="load_depth=True is not supported"):
        odom_dataset(root, odom_lines[:1], load_depth=True)
    with pytest.raises(ValueError, match="malformed kitti_odom split line"):
        odom_dataset(root, ["09a 3 l"])
    calib_path = root / "sequences" / folder / "calib.txt"
    calib_path.unlink()
    with pytest.raises(CalibrationError, match=re.escape(str(calib_path))):
        odom_dataset(root, odom_lines[:1])


def test_odom_missing_frame_is_reported(odom_root: Path, odom_lines: list[str], tmp_path: Path) -> None:
    root = tmp_path / "odom"
    shutil.copytree(odom_root, root)
    sequence, frame, side = odom_lines[0].split()
    deleted = image_file(root, "odom", sequence, int(frame) - 1, side)
    deleted.unlink()
    with pytest.raises(FileNotFoundError, match=rf"split lines reference missing files .*{re.escape(str(deleted))}"):
        odom_dataset(root, odom_lines[:1])


def test_dataloader_batches(raw_root: Path, raw_lines: list[str]) -> None:
    """The default collate stacks items into the schema's batch shapes."""
    dataset = raw_dataset(raw_root, raw_lines[:3], is_train=True)
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=3)))
    assert batch[("color_aug", -1, 1)].shape == (3, 3, HEIGHT // 2, WIDTH // 2)
    assert batch[("K", 0)].shape == (3, 4, 4)
    assert batch["index"].tolist() == [0, 1, 2]
