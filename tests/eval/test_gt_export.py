"""Ground-truth export on the synthetic raw tree, checked against its dense true depth.

The synthetic tree (tests/conftest.py) is 64 x 192 with 10 test lines; its dense truth is the z-depth of the
colour camera at pixel centres (sky = 0). Measured on it: camera_z + round GT differs from the dense truth by a
median of ~0.05 m (a Velodyne point lands up to half a pixel from the pixel centre whose depth it is compared
with; at this small size that often crosses a depth edge); lidar_x + round by a median of +0.26 m (the LiDAR
x axis starts ~0.27 m behind the camera); lidar_x + monodepth2 rounding by a median absolute ~0.23 m
(REFERENCE.md section 6: ~0.24 m).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from plgin_train.data.splits import parse_line, read_split
from plgin_train.data.synthetic import load_dense_depth
from plgin_train.eval.depth import evaluate_depth_maps, main
from plgin_train.eval.gt_export import default_gt_path, export_gt_depths, load_gt_depths

CHOICES = (("camera_z", "round"), ("lidar_x", "round"), ("lidar_x", "monodepth2"))


@pytest.fixture(scope="module")
def exports(synthetic_raw_root: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Path]:
    """One export of the synthetic test split per (depth_source, rounding), outside the read-only tree."""
    out_dir = tmp_path_factory.mktemp("gt_exports")
    return {
        (source, rounding): export_gt_depths(
            synthetic_raw_root, synthetic_raw_root / "splits", out_dir / f"{source}_{rounding}.npz", source, rounding,
            progress=False,
        )
        for source, rounding in CHOICES
    }


@pytest.fixture(scope="module")
def dense_truth(synthetic_raw_root: Path) -> list[np.ndarray]:
    lines = read_split(synthetic_raw_root / "splits", "test")
    return [load_dense_depth(synthetic_raw_root, *parse_line(line)) for line in lines]


def _differences(gt_maps: list[np.ndarray], dense: list[np.ndarray]) -> np.ndarray:
    """GT minus dense truth on pixels where both have a depth."""
    return np.concatenate([gt[(gt > 0) & (d > 0)] - d[(gt > 0) & (d > 0)] for gt, d in zip(gt_maps, dense)])


def test_export_writes_one_map_per_line(synthetic_raw_root: Path, exports: dict) -> None:
    n_lines = len(read_split(synthetic_raw_root / "splits", "test"))
    with np.load(exports[CHOICES[0]], allow_pickle=False) as archive:
        assert sorted(archive.files) == [f"{i:06d}" for i in range(n_lines)]
    maps = load_gt_depths(exports[CHOICES[0]])
    assert len(maps) == n_lines == 10
    for depth in maps:
        assert depth.dtype == np.float32 and depth.shape == (64, 192)
        assert (depth > 0).mean() > 0.3


def test_camera_z_round_agrees_with_dense_truth(exports: dict, dense_truth: list[np.ndarray]) -> None:
    """Median |GT - truth| below 0.08 m (measured ~0.05 m, from half-pixel rounding), median signed ~0."""
    diff = _differences(load_gt_depths(exports[("camera_z", "round")]), dense_truth)
    assert diff.size > 10_000
    assert np.median(np.abs(diff)) < 0.08
    assert abs(np.median(diff)) < 0.01


def test_lidar_x_is_offset_by_the_lidar_origin(exports: dict, dense_truth: list[np.ndarray]) -> None:
    """lidar_x with plain rounding: median GT - truth in [0.2, 0.32] m (the ~0.27 m between the LiDAR and the
    camera along the viewing direction); with monodepth2's extra 1-pixel shift the median |GT - truth| is
    in [0.15, 0.35] m (documented ~0.24 m) and at least 3 times the camera_z + round one."""
    lidar_round = _differences(load_gt_depths(exports[("lidar_x", "round")]), dense_truth)
    assert 0.2 < np.median(lidar_round) < 0.32
    legacy = _differences(load_gt_depths(exports[("lidar_x", "monodepth2")]), dense_truth)
    geometric = _differences(load_gt_depths(exports[("camera_z", "round")]), dense_truth)
    assert 0.15 < np.median(np.abs(legacy)) < 0.35
    assert np.median(np.abs(legacy)) > 3 * np.median(np.abs(geometric))


def test_perfect_prediction_scores(exports: dict, dense_truth: list[np.ndarray]) -> None:
    """disp = 1 / true depth (sky, depth 0, gets disparity 1/80; the GT has no sky points). Against camera_z +
    round GT abs_rel < 0.03 (measured ~0.02, the rounding above); against the legacy lidar_x + monodepth2 GT
    it is > 0.05 (measured ~0.075) and at least 2.5 times larger: a perfect model does not score zero there."""
    disps = [np.where(d > 0, 1.0 / np.maximum(d, 1e-3), 1.0 / 80.0).astype(np.float32) for d in dense_truth]
    geometric = evaluate_depth_maps(load_gt_depths(exports[("camera_z", "round")]), disps, median_scaling=False)
    legacy = evaluate_depth_maps(load_gt_depths(exports[("lidar_x", "monodepth2")]), disps, median_scaling=False)
    assert geometric["abs_rel"] < 0.03
    assert geometric["a1"] > 0.97
    assert legacy["abs_rel"] > 0.05
    assert legacy["abs_rel"] > 2.5 * geometric["abs_rel"]


def test_default_location_and_cli_export_on_the_fly(synthetic_raw_root: Path, tmp_path: Path, capsys) -> None:
    """A split folder without GT: evaluate_depth's main exports to the default path <split>/gt_depths.npz (the
    legacy choice) and says so; the export equals a direct export with the same choice."""
    split = tmp_path / "split"
    split.mkdir()
    shutil.copy(synthetic_raw_root / "splits" / "test_files.txt", split / "test_files.txt")
    assert default_gt_path(split) == split / "gt_depths.npz"
    assert default_gt_path(split, "camera_z", "round") == split / "gt_depths_camera_z_round.npz"
    n_lines = len(read_split(split, "test"))
    np.save(tmp_path / "disps.npy", np.full((n_lines, 16, 48), 0.1, dtype=np.float32))
    result = main(["--data_path", str(synthetic_raw_root), "--split", str(split), "--pred_disps",
                   str(tmp_path / "disps.npy")])
    assert "exporting it" in capsys.readouterr().out
    assert result["gt"] == str(split / "gt_depths.npz")
    assert result["metrics"]["n_images"] == n_lines
    direct = export_gt_depths(synthetic_raw_root, split, tmp_path / "direct.npz", progress=False)
    for a, b in zip(load_gt_depths(split / "gt_depths.npz"), load_gt_depths(direct)):
        np.testing.assert_array_equal(a, b)


def test_missing_scan_names_its_path(synthetic_raw_root: Path, tmp_path: Path) -> None:
    folder, _, _ = parse_line(read_split(synthetic_raw_root / "splits", "test")[0])
    split = tmp_path / "split"
    split.mkdir()
    (split / "test_files.txt").write_text(f"{folder} 0000000099 l\n")
    missing = synthetic_raw_root / folder / "velodyne_points" / "data" / "0000000099.bin"
    with pytest.raises(FileNotFoundError, match=re.escape(str(missing))):
        export_gt_depths(synthetic_raw_root, split, tmp_path / "gt.npz", progress=False)
    assert not (tmp_path / "gt.npz").exists()


def test_bad_choices_and_files(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown depth_source 'velo_z'"):
        export_gt_depths(tmp_path, "eigen", tmp_path / "gt.npz", depth_source="velo_z")
    with pytest.raises(FileNotFoundError, match="gt.npz"):
        load_gt_depths(tmp_path / "gt.npz")
    np.savez(tmp_path / "legacy.npz", data=np.zeros((2, 3, 3)))
    with pytest.raises(ValueError, match="monodepth2's pickled"):
        load_gt_depths(tmp_path / "legacy.npz")
    np.savez(tmp_path / "gap.npz", **{"000000": np.zeros((2, 2)), "000002": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="keys must be"):
        load_gt_depths(tmp_path / "gap.npz")
