"""Eigen-protocol depth metrics against hand-computed values and plain-numpy re-implementations."""

from __future__ import annotations

import json
import math
import sys
import types

import numpy as np
import pytest
import torch

from plgin_train.eval.depth import (
    METRIC_NAMES,
    compute_depth_errors,
    depth_metrics_batch,
    evaluate_depth_maps,
    format_depth_row,
    garg_crop_mask,
    main,
)
from plgin_train.eval.predict import post_process_disparity


def test_compute_depth_errors_by_hand() -> None:
    """gt = [2, 4], pred = [1, 4]: differences [1, 0].

    abs_rel = (1/2 + 0)/2 = 0.25; sq_rel = (1/2 + 0)/2 = 0.25; rmse = sqrt((1 + 0)/2) = sqrt(0.5);
    rmse_log = sqrt((ln 2)^2 / 2) = ln 2 / sqrt 2; ratios max(gt/p, p/gt) = [2, 1]: only the second is below
    1.25, 1.5625 and 1.953125, so a1 = a2 = a3 = 0.5.
    """
    errors = compute_depth_errors(np.array([2.0, 4.0]), np.array([1.0, 4.0]))
    assert errors["abs_rel"] == pytest.approx(0.25)
    assert errors["sq_rel"] == pytest.approx(0.25)
    assert errors["rmse"] == pytest.approx(math.sqrt(0.5))
    assert errors["rmse_log"] == pytest.approx(math.log(2) / math.sqrt(2))
    assert (errors["a1"], errors["a2"], errors["a3"]) == (0.5, 0.5, 0.5)


def test_threshold_accuracies_by_hand() -> None:
    """gt = 1, pred = [1, 1.3, 1.6, 2.5]: ratios 1, 1.3, 1.6, 2.5 against 1.25, 1.5625, 1.953125.

    a1 counts {1} = 1/4, a2 counts {1, 1.3} = 2/4, a3 counts {1, 1.3, 1.6} = 3/4. The ratio is symmetric:
    pred = [1, 1/1.3, 1/1.6, 1/2.5] gives the same.
    """
    for pred in (np.array([1.0, 1.3, 1.6, 2.5]), 1.0 / np.array([1.0, 1.3, 1.6, 2.5])):
        errors = compute_depth_errors(np.ones(4), pred)
        assert (errors["a1"], errors["a2"], errors["a3"]) == (0.25, 0.5, 0.75)


def test_garg_crop_bounds_for_kitti_size() -> None:
    """375 x 1242: rows int(0.40810811*375)=int(153.04)=153 to int(0.99189189*375)=int(371.96)=371 (exclusive),
    cols int(0.03594771*1242)=int(44.65)=44 to int(0.96405229*1242)=int(1197.35)=1197 (exclusive)."""
    top, bottom = int(0.40810811 * 375), int(0.99189189 * 375)
    left, right = int(0.03594771 * 1242), int(0.96405229 * 1242)
    assert (top, bottom, left, right) == (153, 371, 44, 1197)
    mask = garg_crop_mask(375, 1242)
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    assert (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1) == (top, bottom, left, right)
    assert mask.sum() == (bottom - top) * (right - left)


def test_evaluation_uses_only_the_crop() -> None:
    """GT = 10 everywhere; the prediction is exact inside the crop and 1 m outside, no median scaling:
    zero error with the crop, non-zero without."""
    height, width = 40, 100
    crop = garg_crop_mask(height, width)
    gt = np.full((height, width), 10.0)
    disp = np.where(crop, 1 / 10.0, 1.0)
    cropped = evaluate_depth_maps([gt], [disp], median_scaling=False)
    assert cropped["abs_rel"] == pytest.approx(0.0, abs=1e-6)
    full = evaluate_depth_maps([gt], [disp], median_scaling=False, garg_crop=False)
    # abs_rel = (fraction outside the crop) * |10 - 1| / 10.
    assert full["abs_rel"] == pytest.approx((1 - crop.mean()) * 0.9, rel=1e-5)


def _sparse_gt(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    gt = rng.uniform(2.0, 70.0, (height, width))
    gt[rng.random((height, width)) < 0.7] = 0.0
    return gt.astype(np.float32)


def test_median_scaling_removes_a_global_scale() -> None:
    """pred depth = 3 gt at the GT size: ratio = median(gt) / median(3 gt) = 1/3, so every error is 0."""
    rng = np.random.default_rng(0)
    gts = [_sparse_gt(rng, 30, 90) for _ in range(2)]
    disps = [np.where(gt > 0, 1.0 / (3.0 * np.maximum(gt, 1e-3)), 0.5).astype(np.float32) for gt in gts]
    metrics = evaluate_depth_maps(gts, disps)
    for name in ("abs_rel", "sq_rel", "rmse", "rmse_log"):
        assert metrics[name] == pytest.approx(0.0, abs=1e-5)
    assert (metrics["a1"], metrics["a2"], metrics["a3"]) == (1.0, 1.0, 1.0)
    assert metrics["median_scale"] == pytest.approx(1 / 3, rel=1e-5)
    assert metrics["scale_std"] == pytest.approx(0.0, abs=1e-5)
    assert metrics["n_images"] == 2


def test_constant_prediction_matches_plain_numpy() -> None:
    """A constant disparity c gives depth 1/c; median scaling turns it into median(g) on every valid pixel g
    (crop and 1e-3 < g < 80), so each image's metrics follow from g alone, written out here independently.
    The ratio of image i is median(g_i) * c; median_scale is the median of the two ratios (their mean) and
    scale_std = std(ratios / median)."""
    rng = np.random.default_rng(1)
    gts = [_sparse_gt(rng, 60, 200), _sparse_gt(rng, 50, 170)]
    gts[0][0, 0] = 95.0  # above the cap, so must be ignored
    c = 0.2
    disps = np.full((2, 12, 40), c, dtype=np.float32)
    metrics = evaluate_depth_maps(gts, disps)

    expected = {name: [] for name in METRIC_NAMES}
    ratios = []
    for gt in gts:
        h, w = gt.shape
        crop = np.zeros_like(gt, dtype=bool)
        crop[int(0.40810811 * h) : int(0.99189189 * h), int(0.03594771 * w) : int(0.96405229 * w)] = True
        g = gt[crop & (gt > 1e-3) & (gt < 80)].astype(np.float64)
        p = np.full_like(g, np.median(g))
        ratios.append(np.median(g) * c)
        expected["abs_rel"].append(np.mean(np.abs(g - p) / g))
        expected["sq_rel"].append(np.mean((g - p) ** 2 / g))
        expected["rmse"].append(np.sqrt(np.mean((g - p) ** 2)))
        expected["rmse_log"].append(np.sqrt(np.mean((np.log(g) - np.log(p)) ** 2)))
        ratio = np.maximum(g / p, p / g)
        for k in (1, 2, 3):
            expected[f"a{k}"].append(np.mean(ratio < 1.25**k))
    for name in METRIC_NAMES:
        assert metrics[name] == pytest.approx(np.mean(expected[name]), rel=1e-5), name
    assert metrics["median_scale"] == pytest.approx(np.mean(ratios), rel=1e-5)
    assert metrics["scale_std"] == pytest.approx(np.std(np.array(ratios) / np.mean(ratios)), rel=1e-4)


def test_fixed_scale_factor_without_median_scaling() -> None:
    """Without median scaling, pred = scale_factor / disp: disp = 1, factor 5 against GT 5 is exact; against
    GT 10 abs_rel = 0.5."""
    gt = np.full((8, 8), 5.0)
    metrics = evaluate_depth_maps([gt, 2 * gt], [np.ones((4, 4))] * 2, False, 5.0, garg_crop=False)
    assert metrics["abs_rel"] == pytest.approx((0.0 + 0.5) / 2)
    assert (metrics["median_scale"], metrics["scale_std"]) == (5.0, 0.0)
    with pytest.raises(ValueError, match="scale_factor"):
        evaluate_depth_maps([gt], [np.ones((4, 4))], median_scaling=True, scale_factor=5.0)


def test_disparity_not_depth_is_resized() -> None:
    """Disparity [1, 0.25] (depths 1, 4) resized from width 2 to 4 (bilinear, half-pixel centres: source
    x = -0.25, 0.25, 0.75, 1.25, clamped at the borders) gives weights (1, 0), (0.75, 0.25), (0.25, 0.75),
    (0, 1): disparities [1, 0.8125, 0.4375, 0.25] -> depths [1, 16/13, 16/7, 4]. Resizing the depth instead
    would give [1, 1.75, 3.25, 4]. With GT equal to the first, the error is 0; with GT equal to the second
    it is not."""
    disp = np.array([[1.0, 0.25]] * 2, dtype=np.float32)
    from_disp = np.array([[1.0, 16 / 13, 16 / 7, 4.0]] * 2)
    from_depth = np.array([[1.0, 1.75, 3.25, 4.0]] * 2)
    exact = evaluate_depth_maps([from_disp], [disp], median_scaling=False, garg_crop=False)
    assert exact["abs_rel"] == pytest.approx(0.0, abs=1e-6)
    wrong = evaluate_depth_maps([from_depth], [disp], median_scaling=False, garg_crop=False)
    # |1.75 - 16/13| / 1.75 and |3.25 - 16/7| / 3.25 on half the pixels.
    expected = (abs(1.75 - 16 / 13) / 1.75 + abs(3.25 - 16 / 7) / 3.25) / 4
    assert wrong["abs_rel"] == pytest.approx(expected, rel=1e-5)


def test_bad_inputs_raise_with_index() -> None:
    gt = np.full((10, 10), 5.0)
    good = np.ones((5, 5))
    nan = good.copy()
    nan[2, 2] = np.nan
    with pytest.raises(ValueError, match="image 1: .*NaN"):
        evaluate_depth_maps([gt, gt], [good, nan])
    inf = good.copy()
    inf[0, 0] = np.inf
    with pytest.raises(ValueError, match="image 0: .*inf"):
        evaluate_depth_maps([gt], [inf])
    with pytest.raises(ValueError, match="image 1: .*non-positive"):
        evaluate_depth_maps([gt, gt], [good, np.zeros((5, 5))])
    with pytest.raises(ValueError, match="3 predicted disparities for 2 ground-truth"):
        evaluate_depth_maps([gt, gt], [good] * 3)
    with pytest.raises(ValueError, match="image 1: no valid ground-truth pixel"):
        evaluate_depth_maps([gt, np.zeros((10, 10))], [good, good])
    beyond_cap = np.full((10, 10), 85.0)
    with pytest.raises(ValueError, match="image 0: no valid ground-truth pixel"):
        evaluate_depth_maps([beyond_cap], [good])
    with pytest.raises(ValueError, match="image 0: .*2-D"):
        evaluate_depth_maps([gt], [np.ones((1, 5, 5))])


@pytest.mark.parametrize("dtype, rel", [(torch.float64, 1e-9), (torch.float32, 1e-4)])
def test_torch_batch_matches_numpy(dtype: torch.dtype, rel: float) -> None:
    """Same GT and prediction through both paths; the prediction (20 x 70) is upsampled to GT 48 x 160 by a
    non-integer factor, and the batch means must equal the numpy means over the same images."""
    rng = np.random.default_rng(2)
    gts = np.stack([_sparse_gt(rng, 48, 160) for _ in range(3)])
    depth = rng.uniform(1.0, 60.0, (3, 20, 70))
    batch = depth_metrics_batch(torch.from_numpy(gts)[:, None].to(dtype), torch.from_numpy(depth)[:, None].to(dtype))
    reference = evaluate_depth_maps(list(gts), list(1.0 / depth))
    assert batch["n_images"] == 3
    for name in METRIC_NAMES:
        assert batch[name] == pytest.approx(reference[name], rel=rel, abs=1e-7), name
    unscaled = depth_metrics_batch(
        torch.from_numpy(gts)[:, None], torch.from_numpy(depth)[:, None], median_scaling=False, garg_crop=False
    )
    reference = evaluate_depth_maps(list(gts), list(1.0 / depth), median_scaling=False, garg_crop=False)
    for name in METRIC_NAMES:
        assert unscaled[name] == pytest.approx(reference[name], rel=1e-4, abs=1e-7), name


def test_torch_batch_of_mixed_sizes_matches_numpy() -> None:
    """A batch mixing two dates' GT sizes (48 x 160 and 46 x 154, like 2011_09_26 and 2011_09_28 at a quarter
    scale) as collate_batch delivers it, a list: each image is scored at its own size (its own resize and
    Garg crop), so the batch means equal the numpy evaluator's over the same images."""
    rng = np.random.default_rng(5)
    gts = [_sparse_gt(rng, 48, 160), _sparse_gt(rng, 46, 154), _sparse_gt(rng, 48, 160)]
    depth = rng.uniform(1.0, 60.0, (3, 20, 70))
    batch = depth_metrics_batch([torch.from_numpy(g)[None] for g in gts], torch.from_numpy(depth)[:, None])
    reference = evaluate_depth_maps(gts, list(1.0 / depth))
    assert batch["n_images"] == 3
    for name in METRIC_NAMES:
        assert batch[name] == pytest.approx(reference[name], rel=1e-9, abs=1e-9), name
    with pytest.raises(ValueError, match="batch sizes differ"):
        depth_metrics_batch([torch.from_numpy(g)[None] for g in gts[:2]], torch.from_numpy(depth)[:, None])


def test_torch_batch_errors() -> None:
    gt = torch.full((2, 1, 8, 8), 5.0)
    depth = torch.ones(2, 1, 4, 4)
    depth[1, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="image 1"):
        depth_metrics_batch(gt, depth)
    with pytest.raises(ValueError, match="batch sizes differ"):
        depth_metrics_batch(gt, torch.ones(3, 1, 4, 4))
    gt[0] = 0.0
    with pytest.raises(ValueError, match="image 0: no valid"):
        depth_metrics_batch(gt, torch.ones(2, 1, 4, 4))


def test_post_process_ramps() -> None:
    """W = 41, x = k/40. disp = 1, the flipped prediction (as predicted) holds its column index j, so flipped
    back it holds 40 - k. l_mask(k) = 1 - clip(20 (k/40 - 0.05), 0, 1): 1 for k <= 2, 0.5 at k = 3, 0 from
    k = 4; r_mask(k) = l_mask(40 - k).

    k = 0: l_mask 1 -> flipped-back value 40. k = 40: r_mask 1 -> plain value 1. k = 20: both masks 0 ->
    mean (1 + 20) / 2 = 10.5. k = 3: 0.5 * 37 + 0.5 * mean(1, 37) = 18.5 + 9.5 = 28. k = 37: 0.5 * 1 +
    0.5 * mean(1, 3) = 1.5.
    """
    disp = np.ones((2, 5, 41))
    flipped = np.broadcast_to(np.arange(41.0), (2, 5, 41)).copy()
    merged = post_process_disparity(disp, flipped)
    expected = {0: 40.0, 40: 1.0, 20: 10.5, 3: 28.0, 37: 1.5}
    for column, value in expected.items():
        np.testing.assert_allclose(merged[..., column], value)
    merged_torch = post_process_disparity(torch.from_numpy(disp), torch.from_numpy(flipped))
    assert isinstance(merged_torch, torch.Tensor)
    np.testing.assert_allclose(merged_torch.numpy(), merged)
    with pytest.raises(ValueError, match="differ in shape"):
        post_process_disparity(disp, flipped[..., :40])


def test_format_depth_row() -> None:
    metrics = dict(zip(METRIC_NAMES, (0.1154, 0.9031, 4.8634, 0.1932, 0.8771, 0.9594, 0.9815)))
    header, row = format_depth_row(metrics).splitlines()
    assert header.split(" | ")[0].strip() == "abs_rel" and header.split(" | ")[-1].strip() == "a3"
    cells = [cell.strip() for cell in row.split(" | ")]
    assert cells == ["0.115", "0.903", "4.863", "0.193", "0.877", "0.959", "0.982"]
    with pytest.raises(KeyError, match="rmse_log"):
        format_depth_row({k: v for k, v in metrics.items() if k != "rmse_log"})


def _write_split(tmp_path, n_lines: int):
    split = tmp_path / "split"
    split.mkdir()
    (split / "test_files.txt").write_text(
        "".join(f"2011_09_26/2011_09_26_drive_0001_sync {i} l\n" for i in range(n_lines))
    )
    return split


def test_main_with_saved_predictions(tmp_path) -> None:
    """main() on a 2-line split with GT 10 m and disparity 0.5 (depth 2): median scaling makes it exact, the
    median ratio is 5, and the JSON holds what was printed."""
    split = _write_split(tmp_path, 2)
    gt = {f"{i:06d}": np.full((20, 60), 10.0, dtype=np.float32) for i in range(2)}
    np.savez_compressed(split / "gt_depths.npz", **gt)
    np.save(tmp_path / "disps.npy", np.full((2, 10, 30), 0.5, dtype=np.float32))
    out = tmp_path / "out" / "metrics.json"
    result = main(["--split", str(split), "--pred_disps", str(tmp_path / "disps.npy"), "--json", str(out)])
    assert result["metrics"]["abs_rel"] == pytest.approx(0.0, abs=1e-6)
    assert result["metrics"]["median_scale"] == pytest.approx(5.0)
    assert json.loads(out.read_text())["metrics"] == result["metrics"]
    np.save(tmp_path / "short.npy", np.full((1, 10, 30), 0.5, dtype=np.float32))
    with pytest.raises(SystemExit, match="1 predicted disparities for 2"):
        main(["--split", str(split), "--pred_disps", str(tmp_path / "short.npy")])


def test_main_without_gt_or_with_bad_options(tmp_path) -> None:
    """Missing GT and no --data_path is an error naming the file; --post_process without --checkpoint and an
    unknown --device are one-line errors too."""
    split = _write_split(tmp_path, 1)
    np.save(tmp_path / "disps.npy", np.ones((1, 4, 4), dtype=np.float32))
    with pytest.raises(SystemExit, match="gt_depths.npz does not exist"):
        main(["--split", str(split), "--pred_disps", str(tmp_path / "disps.npy")])
    np.savez_compressed(split / "gt_depths.npz", **{"000000": np.full((8, 8), 5.0, dtype=np.float32)})
    with pytest.raises(SystemExit, match="--post_process needs --checkpoint"):
        main(["--split", str(split), "--pred_disps", str(tmp_path / "disps.npy"), "--post_process"])
    with pytest.raises(SystemExit, match=r"'--device': 'gpu' is not a device"):
        main(["--split", str(split), "--checkpoint", "run", "--data_path", str(tmp_path), "--device", "gpu"])


def test_main_calls_the_checkpoint_hook(tmp_path, monkeypatch) -> None:
    """--checkpoint hands (checkpoint, data_path, split, device, batch_size, post_process) to
    plgin_train.eval.predict.predict_disparities and evaluates what it returns; --save_pred stores it."""
    split = _write_split(tmp_path, 2)
    np.savez_compressed(split / "gt_depths.npz", **{f"{i:06d}": np.full((8, 8), 4.0, np.float32) for i in range(2)})
    calls = []

    def predict_disparities(checkpoint, data_path, split_name, device, batch_size, post_process):
        calls.append((checkpoint, data_path, split_name, device, batch_size, post_process))
        return np.full((2, 4, 4), 0.25, dtype=np.float32)

    module = types.ModuleType("plgin_train.eval.predict")
    module.predict_disparities = predict_disparities
    monkeypatch.setitem(sys.modules, "plgin_train.eval.predict", module)
    result = main(
        [
            "--split",
            str(split),
            "--checkpoint",
            "run",
            "--data_path",
            str(tmp_path),
            "--device",
            "cpu",
            "--batch_size",
            "3",
            "--post_process",
            "--no_median_scaling",
            "--save_pred",
            str(tmp_path / "p.npy"),
        ]
    )
    assert calls == [("run", str(tmp_path), str(split), torch.device("cpu"), 3, True)]
    assert result["metrics"]["abs_rel"] == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_array_equal(np.load(tmp_path / "p.npy"), np.full((2, 4, 4), 0.25))
