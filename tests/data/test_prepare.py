"""``plgin_train.data.prepare`` on copies of the synthetic trees (4 drives x 14 frames x 2 cameras = 112 images, on
two dates of two image sizes)."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from plgin_train.data import prepare as prep
from plgin_train.data.check import check_data
from plgin_train.data.kitti import KittiOdomDataset, KittiRawDataset
from plgin_train.data.prepare import PrepareError, main, prepare

N_IMAGES = 4 * 14 * 2


@pytest.fixture()
def tree(synthetic_raw_root: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(synthetic_raw_root, tmp_path / "raw", ignore=shutil.ignore_patterns("synthetic_gt")))


def pngs(root: Path) -> list[Path]:
    return sorted(root.glob("*/*_sync/image_0[23]/data/*.png"))


def test_jpeg_in_place_resumable_then_delete(tree, capsys):
    """112 JPEGs next to the PNGs, each decoding to exactly what PIL's own encoding of the PNG at monodepth2's
    settings (quality 92, 4:2:0) decodes to; a rerun writes only what is missing; --delete_png then removes
    the 112 PNGs and the check passes on JPEG."""
    assert main(["--data_path", str(tree), "--jpeg", "--no-progress"]) == 0
    assert capsys.readouterr().out.startswith(f"{N_IMAGES} images: {N_IMAGES} written, 0 already there")
    for png in pngs(tree)[:3]:
        reference = io.BytesIO()
        with Image.open(png) as image:
            image.convert("RGB").save(reference, "JPEG", quality=92, subsampling="4:2:0")
        with Image.open(reference) as expected, Image.open(png.with_suffix(".jpg")) as written:
            assert np.array_equal(np.asarray(expected), np.asarray(written))
    jpg = pngs(tree)[5].with_suffix(".jpg")
    jpg.unlink()
    jpg.with_name(jpg.stem + ".tmp.jpg").write_bytes(b"partial")  # an interrupted write
    assert prepare(tree, jpeg=True, progress=False) == {
        "images": N_IMAGES,
        "written": 1,
        "skipped": N_IMAGES - 1,
        "deleted": 0,
    }
    assert prepare(tree, jpeg=True, delete_png=True, progress=False)["deleted"] == N_IMAGES
    assert not pngs(tree)
    assert check_data(tree, str(tree / "splits"), png=False).ok


def test_output_that_does_not_decode_keeps_the_png(tree, monkeypatch):
    """A broken encoder: the first output fails verification, the error names it, and no PNG is deleted."""

    def broken_save(self, path, *args, **kwargs):
        Path(path).write_bytes(b"not an image")

    monkeypatch.setattr(prep.Image.Image, "save", broken_save)
    with pytest.raises(PrepareError, match=r"\.tmp\.jpg does not decode after writing it"):
        prepare(tree, jpeg=True, delete_png=True, jobs=1, progress=False)
    assert len(pngs(tree)) == N_IMAGES and not list(tree.rglob("0*.jpg"))


def test_bad_arguments(tree, capsys):
    assert main(["--data_path", str(tree), "--resize", "96x32", "--delete_png", "--jpeg"]) == 2
    assert "--delete_png needs in-place --jpeg" in capsys.readouterr().err
    assert main(["--data_path", str(tree), "--resize", "96by32"]) == 2
    assert "expected WIDTHxHEIGHT" in capsys.readouterr().err
    assert main(["--data_path", str(tree / "splits"), "--jpeg"]) == 2
    assert "no KITTI image folders" in capsys.readouterr().err


def dataset_pair(cls, root: Path, lines: list[str], height: int, width: int):
    kwargs = dict(root=str(root), filenames=lines, height=height, width=width, png=True, scales=[0, 1])
    return cls(**kwargs, use_resized=False), cls(**kwargs)


def test_resized_cache_is_picked_up_at_the_training_size(tree):
    """The cache at 96x32 holds what the dataset computes at load time, rounded to 8 bits: scale-0 images
    differ by at most 0.5/255; scale 1 is resized from scale 0, so by at most that too (a convex combination);
    K is the same (it comes from the calibration at S_rect, not from the image size). The dataset ignores the
    cache at another training size, and while the manifest says it is incomplete."""
    counts = prepare(tree, resize=(96, 32), progress=False)
    assert counts == {"images": N_IMAGES, "written": N_IMAGES, "skipped": 0, "deleted": 0}
    cache = tree / "resized" / "96x32"
    manifest = json.loads((cache / "prepare.json").read_text())
    assert manifest["complete"] and manifest["ext"] == ".png"
    assert manifest["original_sizes"]["2011_09_26/2011_09_26_drive_0001_sync/image_02/data"] == [64, 192]
    assert manifest["original_sizes"]["2011_09_28/2011_09_28_drive_0002_sync/image_02/data"] == [63, 189]
    every = (tree / "splits" / "train_files.txt").read_text().splitlines()
    # lines of both dates: the cache holds each date's images at the one training size
    lines = [x for x in every if x.startswith("2011_09_26")][:2] + [x for x in every if x.startswith("2011_09_28")][:2]
    direct, cached = dataset_pair(KittiRawDataset, tree, lines, 32, 96)
    assert cached.image_root == cache and direct.image_root == tree
    for index in range(len(lines)):
        a, b = (
            direct.load_item(index, cached.sample_augmentation()),
            cached.load_item(index, cached.sample_augmentation()),
        )
        for key in (("color", 0, 0), ("color", -1, 0), ("color", 1, 1)):
            assert (a[key] - b[key]).abs().max() <= 0.5 / 255 + 1e-6
        assert torch.equal(a[("K", 0)], b[("K", 0)])
    assert KittiRawDataset(root=str(tree), filenames=lines, height=64, width=192, png=True).image_root == tree
    manifest["complete"] = False
    (cache / "prepare.json").write_text(json.dumps(manifest))
    assert KittiRawDataset(root=str(tree), filenames=lines, height=32, width=96, png=True).image_root == tree


def test_resized_odometry_cache_keeps_the_original_intrinsics(synthetic_odom_root, tmp_path):
    """Odometry K is scaled from the image size, which the manifest gives for the cache: the same K as
    without the cache (the JPEG cache is read whatever data.png says)."""
    root = Path(shutil.copytree(synthetic_odom_root, tmp_path / "odom", ignore=shutil.ignore_patterns("synthetic_gt")))
    prepare(root, jpeg=True, resize=(96, 32), progress=False)
    lines = ["0 3 l", "1 5 r"]
    direct, cached = dataset_pair(KittiOdomDataset, root, lines, 32, 96)
    assert cached.ext == ".jpg" and cached.image_path("00", 3, "l").endswith(
        "resized/96x32/sequences/00/image_2/000003.jpg"
    )
    for index in range(2):
        a, b = (
            direct.load_item(index, cached.sample_augmentation()),
            cached.load_item(index, cached.sample_augmentation()),
        )
        assert torch.equal(a[("K", 0)], b[("K", 0)]) and torch.equal(a[("K", 1)], b[("K", 1)])
        assert b[("color", 0, 0)].shape == (3, 32, 96)
    with Image.open(cached.image_path("00", 3, "l")) as image:
        assert image.size == (96, 32) and image.format == "JPEG"
