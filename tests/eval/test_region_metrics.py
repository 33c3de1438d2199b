"""Per-region depth metrics (moving-object masks, depth bins) on hand-made maps, the mask loader and
``evaluate_depth --regions``."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from plgin_train.data.synthetic import generate_raw
from plgin_train.eval.depth import (
    cross_regions,
    depth_bin_regions,
    evaluate_depth_maps,
    garg_crop_mask,
    has_region_masks,
    load_region_masks,
    main,
    region_mask_path,
)
from plgin_train.eval.gt_export import export_gt_depths, load_gt_depths

H, W = 4, 6
#: Three pixels of the 4 x 6 image: the "moving" region of the hand-made maps.
REGION = [(0, 0), (1, 2), (3, 5)]


def _region_mask() -> np.ndarray:
    mask = np.zeros((H, W), dtype=bool)
    for row, col in REGION:
        mask[row, col] = True
    return mask


def _maps() -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Image 0: GT 10 m everywhere, predicted 10 m except 20 m on the 3 region pixels (the median stays 10, so
    the scale is 1). Image 1: GT 10 m, predicted 5 m except 10 m on the region (median 5, scale 2: the region is
    then predicted at 20 m, not at its own median's 10 m)."""
    region = _region_mask()
    depth0 = np.where(region, 20.0, 10.0)
    depth1 = np.where(region, 10.0, 5.0)
    gts = [np.full((H, W), 10.0), np.full((H, W), 10.0)]
    return gts, 1.0 / np.stack([depth0, depth1]), region


def test_region_metrics_by_hand() -> None:
    """Region: 3 pixels at twice the GT after scaling in both images: Abs Rel |10 - 20| / 10 = 1, Sq Rel
    100 / 10 = 10, RMSE 10, RMSE log ln 2, a1 = a2 = a3 = 0 (the ratio 2 is above 1.25^3 = 1.953).
    Static: the other 21 pixels exact. Whole image: 3 of 24 pixels off, Abs Rel 3 / 24."""
    gts, disps, region = _maps()
    result = evaluate_depth_maps(
        gts, disps, garg_crop=False, regions={"moving": [region, region], "static": [~region, ~region]}
    )
    moving, static = result["regions"]["moving"], result["regions"]["static"]
    assert moving["n_images"] == 2 and moving["n_pixels"] == 6
    assert moving["abs_rel"] == pytest.approx(1.0)
    assert moving["sq_rel"] == pytest.approx(10.0)
    assert moving["rmse"] == pytest.approx(10.0)
    assert moving["rmse_log"] == pytest.approx(np.log(2.0))
    assert (moving["a1"], moving["a2"], moving["a3"]) == (0.0, 0.0, 0.0)  # 1.25^3 = 1.953 < 2
    assert moving["log_bias"] == pytest.approx(np.log(2.0))  # predicted twice as far as the ground truth
    assert static["n_pixels"] == 42 and static["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert static["a1"] == 1.0
    assert result["abs_rel"] == pytest.approx(3 / 24)
    # The whole-image numbers do not change when regions are asked for.
    plain = evaluate_depth_maps(gts, disps, garg_crop=False)
    assert {k: result[k] for k in plain} == plain


def test_region_pixels_are_the_scored_pixels_and_empty_images_are_left_out() -> None:
    """A region pixel without ground truth (gt = 0) is not scored; an image whose region has no scored pixel is
    left out of the region's mean and is NaN in ``regions_per_image``."""
    gts, disps, region = _maps()
    gts[0][0, 0] = 0.0  # one region pixel of image 0 loses its GT
    gts[1][region] = 0.0  # image 1's region has no GT at all
    result = evaluate_depth_maps(gts, disps, garg_crop=False, regions={"moving": [region, region]}, per_image=True)
    moving = result["regions"]["moving"]
    assert moving["n_images"] == 1 and moving["n_pixels"] == 2
    assert moving["abs_rel"] == pytest.approx(1.0)
    per_image = result["regions_per_image"]["moving"]["abs_rel"]
    assert per_image[0] == pytest.approx(1.0) and np.isnan(per_image[1])
    # Image 1 without its region's GT: every scored pixel exact; image 0: 2 of 23 scored pixels off.
    assert result["per_image"]["abs_rel"] == pytest.approx([2 / 23, 0.0])


def test_depth_bins_by_hand() -> None:
    """GT 5 m on the left half, 30 m on the right, prediction exact except 60 m on the right's top row: with bins
    0-10-40 m the near bin is exact and the far bin has 3 of its 12 pixels at twice the GT (Abs Rel 0.25,
    log bias ln(2) / 4); the scale stays 1 (the medians of prediction and GT: 17.5)."""
    gt = np.where(np.arange(W) < 3, 5.0, 30.0) * np.ones((H, 1))
    pred = gt.copy()
    pred[0, 3:] = 60.0
    regions = depth_bin_regions([gt], (0, 10, 40))
    assert list(regions) == ["0-10 m", "10-40 m"]
    result = evaluate_depth_maps([gt], 1.0 / pred[None], garg_crop=False, regions=regions)
    near, far = result["regions"]["0-10 m"], result["regions"]["10-40 m"]
    assert near["abs_rel"] == pytest.approx(0.0, abs=1e-12) and near["n_pixels"] == 12
    assert far["abs_rel"] == pytest.approx(0.25) and far["log_bias"] == pytest.approx(np.log(2.0) / 4)
    with pytest.raises(ValueError, match="increasing"):
        depth_bin_regions([gt], (10, 5))


def test_crossed_regions_by_hand() -> None:
    """The maps of the bin test with the top row as a mask region: its far half (the three 60 m pixels) has Abs
    Rel 1 and log bias ln(2), its near half is exact, and the far bin without the top row is exact."""
    gt = np.where(np.arange(W) < 3, 5.0, 30.0) * np.ones((H, 1))
    pred = gt.copy()
    pred[0, 3:] = 60.0
    top = np.zeros((H, W), dtype=bool)
    top[0] = True
    crossed = cross_regions({"top": [top], "rest": [~top]}, depth_bin_regions([gt], (0, 10, 40)))
    assert list(crossed) == ["top, 0-10 m", "top, 10-40 m", "rest, 0-10 m", "rest, 10-40 m"]
    assert [int(crossed[name][0].sum()) for name in crossed] == [3, 3, 9, 9]
    result = evaluate_depth_maps([gt], 1.0 / pred[None], garg_crop=False, regions=crossed)["regions"]
    assert result["top, 10-40 m"]["abs_rel"] == pytest.approx(1.0)
    assert result["top, 10-40 m"]["log_bias"] == pytest.approx(np.log(2.0))
    assert result["top, 0-10 m"]["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert result["rest, 10-40 m"]["abs_rel"] == pytest.approx(0.0, abs=1e-12)


def test_region_masks_are_checked() -> None:
    gts, disps, region = _maps()
    with pytest.raises(ValueError, match="region 'moving': 1 masks for 2"):
        evaluate_depth_maps(gts, disps, regions={"moving": [region]})
    with pytest.raises(ValueError, match=r"image 1: region 'moving' mask is \(3, 6\)"):
        evaluate_depth_maps(gts, disps, regions={"moving": [region, region[:3]]})


LINES = ["2011_09_26/2011_09_26_drive_0001_sync 3 l", "2011_09_26/2011_09_26_drive_0001_sync 4 r"]


def _write_masks(root, masks) -> None:
    for line, mask in zip(LINES, masks):
        path = region_mask_path(root, line)
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), mask.astype(np.uint8) * 255)


def test_load_region_masks(tmp_path) -> None:
    """Masks are read from ``<root>/<folder>/moving_0{2,3}/<frame:010d>.png`` by the line's side; ``static`` is
    the complement; a missing file is named."""
    assert region_mask_path(tmp_path, LINES[1]) == (
        tmp_path / "2011_09_26/2011_09_26_drive_0001_sync/moving_03/0000000004.png"
    )
    region = _region_mask()
    _write_masks(tmp_path, [region, ~region])
    masks = load_region_masks(tmp_path, LINES)
    np.testing.assert_array_equal(masks["moving"][0], region)
    np.testing.assert_array_equal(masks["moving"][1], ~region)
    np.testing.assert_array_equal(masks["static"][0], ~region)
    assert has_region_masks(tmp_path, LINES)
    assert not has_region_masks(tmp_path, [*LINES, "2011_09_26/2011_09_26_drive_0001_sync 5 l"])
    with pytest.raises(FileNotFoundError, match="moving_02/0000000005.png"):
        load_region_masks(tmp_path, ["2011_09_26/2011_09_26_drive_0001_sync 5 l"])


def test_evaluate_depth_regions_from_the_command_line(tmp_path, capsys) -> None:
    """``evaluate_depth --regions --mask_root`` scores the hand-made maps' region as computed by hand above, and
    prints and stores it; without masks on disk it names the missing file."""
    split = tmp_path / "split"
    split.mkdir()
    (split / "test_files.txt").write_text("".join(line + "\n" for line in LINES))
    gts, disps, region = _maps()
    np.savez_compressed(split / "gt_depths.npz", **{f"{i:06d}": g.astype(np.float32) for i, g in enumerate(gts)})
    np.save(tmp_path / "disps.npy", disps.astype(np.float32))
    _write_masks(tmp_path / "masks", [region, region])
    out = tmp_path / "metrics.json"

    def evaluate(*flags: str) -> dict:
        common = [
            "--split",
            str(split),
            "--pred_disps",
            str(tmp_path / "disps.npy"),
            "--gt",
            str(split / "gt_depths.npz"),
        ]
        return main([*common, *flags])

    masks = ("--regions", "--mask_root", str(tmp_path / "masks"), "--depth_source", "camera_z")
    result = evaluate(*masks, "--json", str(out))
    # camera_z keeps the Garg crop: of a 4 x 6 map rows 1-2 and columns 0-4, 10 pixels, one of them, (1, 2), in
    # the region; each image's scale still makes the region pixel 20 m against 10 m.
    moving, static = result["metrics"]["regions"]["moving"], result["metrics"]["regions"]["static"]
    assert (moving["n_images"], moving["n_pixels"], static["n_pixels"]) == (2, 2, 18)
    assert moving["abs_rel"] == pytest.approx(1.0) and moving["rmse"] == pytest.approx(10.0)
    assert static["abs_rel"] == pytest.approx(0.0, abs=1e-6)
    assert json.loads(out.read_text())["metrics"]["regions"]["moving"]["n_pixels"] == 2
    # --depth_bins adds GT-depth bins: every GT is 10 m, so 5-20 m holds all 20 scored pixels and 0-5 m none
    binned = evaluate("--depth_bins", "0,5,20")["metrics"]["regions"]
    assert (binned["0-5 m"]["n_images"], binned["5-20 m"]["n_pixels"]) == (0, 20)
    assert binned["5-20 m"]["abs_rel"] == pytest.approx(result["metrics"]["abs_rel"])
    # both: the mask regions split by the bins; every GT is in 5-20 m, so "moving, 5-20 m" is the moving region
    both = evaluate(*masks, "--depth_bins", "0,5,20")["metrics"]["regions"]
    assert both["moving, 5-20 m"]["n_pixels"] == 2 and both["moving, 5-20 m"]["abs_rel"] == pytest.approx(1.0)
    assert both["static, 0-5 m"]["n_images"] == 0
    printed = capsys.readouterr().out
    assert "region moving: 2 images, 2 scored pixels, log bias +0.693" in printed
    assert "region static, 0-5 m: no scored pixel" in printed
    with pytest.raises(SystemExit, match="region mask not found: .*moving_02/0000000003.png"):
        evaluate("--regions", "--mask_root", str(tmp_path / "elsewhere"))
    with pytest.raises(SystemExit, match="--regions needs --mask_root or --data_path"):
        main(["--split", str(split), "--pred_disps", str(tmp_path / "disps.npy"), "--regions"])


def test_evaluate_depth_regions_on_the_synthetic_twin(tmp_path) -> None:
    """On generated data with moving cars (two dates of two sizes), ``--regions`` finds the masks under
    DATA_PATH/synthetic_gt by itself; the masks have the ground truth's size, the moving cars hold scored pixels,
    and the moving and static regions split the scored pixels between them."""
    root = generate_raw(
        tmp_path / "twin",
        height=32,
        width=96,
        n_drives=3,
        n_frames=7,
        n_dates=2,
        n_test_drives=2,
        moving_cars=3,
        seed=0,
        workers=1,
        progress=False,
    )
    split = root / "splits"
    lines = [line for line in (split / "test_files.txt").read_text().splitlines() if line.strip()]
    assert has_region_masks(root / "synthetic_gt", lines)
    gt_path = export_gt_depths(root, split, depth_source="camera_z", rounding="round", progress=False)
    gts = load_gt_depths(gt_path)
    assert len({g.shape for g in gts}) == 2  # the test drives are on two dates
    np.save(tmp_path / "disps.npy", np.full((len(lines), 16, 48), 0.1, dtype=np.float32))
    result = main(
        [
            "--split",
            str(split),
            "--pred_disps",
            str(tmp_path / "disps.npy"),
            "--data_path",
            str(root),
            "--depth_source",
            "camera_z",
            "--rounding",
            "round",
            "--regions",
        ]
    )
    regions = result["metrics"]["regions"]
    scored = sum(int(((g > 1e-3) & (g < 80) & garg_crop_mask(*g.shape)).sum()) for g in gts)
    assert regions["moving"]["n_pixels"] > 0
    assert regions["moving"]["n_pixels"] + regions["static"]["n_pixels"] == scored
