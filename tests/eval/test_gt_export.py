"""Ground-truth export on the synthetic raw tree, checked against its dense true depth, and from
depth-annotated 16-bit PNGs written by the tests.

The synthetic tree (tests/conftest.py) is 64 x 192 with 10 test lines; its dense truth is the z-depth of the
colour camera at pixel centres (sky = 0). Measured on it: camera_z + round GT differs from the dense truth by a
median of ~0.05 m (a Velodyne point lands up to half a pixel from the pixel centre whose depth it is compared
with; at this small size that often crosses a depth edge); lidar_x + round by a median of +0.26 m (the LiDAR
x axis starts ~0.27 m behind the camera); lidar_x + monodepth2 rounding by a median absolute ~0.23 m
(the one-pixel shift of monodepth2's ``generate_depth_map`` adds to the LiDAR offset).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from plgin_train.data.splits import parse_line, read_split
from plgin_train.data.synthetic import load_dense_depth
from plgin_train.eval.depth import evaluate_depth_maps, main
from plgin_train.eval.gt_export import (
    default_depth_source,
    default_gt_path,
    evaluation_protocol,
    export_gt_depths,
    load_gt_depths,
)

CHOICES = (("camera_z", "round"), ("lidar_x", "round"), ("lidar_x", "monodepth2"))


@pytest.fixture(scope="module")
def exports(synthetic_raw_root: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Path]:
    """One export of the synthetic test split per (depth_source, rounding), outside the read-only tree."""
    out_dir = tmp_path_factory.mktemp("gt_exports")
    return {
        (source, rounding): export_gt_depths(
            synthetic_raw_root,
            synthetic_raw_root / "splits",
            out_dir / f"{source}_{rounding}.npz",
            source,
            rounding,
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
    assert len(maps) == n_lines == 20  # 2 test drives x 10 lines
    sizes = {"2011_09_26": (64, 192), "2011_09_28": (63, 189)}  # each at its own date's image size
    lines = read_split(synthetic_raw_root / "splits", "test")
    for depth, line in zip(maps, lines):
        assert depth.dtype == np.float32 and depth.shape == sizes[line.split("/")[0]]
        assert (depth > 0).mean() > 0.3
    assert {line.split("/")[0] for line in lines} == set(sizes)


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
    result = main(
        ["--data_path", str(synthetic_raw_root), "--split", str(split), "--pred_disps", str(tmp_path / "disps.npy")]
    )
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


ANNOTATED_FOLDER = "2011_09_26/2011_09_26_drive_0002_sync"


def _write_annotated(root: Path, frame: int, values: np.ndarray, camera: str = "image_02") -> Path:
    """A 16-bit depth PNG (KITTI's depth-annotated format, depth * 256) where gt_export looks for it."""
    path = root / ANNOTATED_FOLDER / "proj_depth" / "groundtruth" / camera / f"{frame:010d}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(values.astype(np.uint16)).save(path)
    return path


def _benchmark_split(tmp_path: Path, lines: list[str]) -> Path:
    """A split folder named eigen_benchmark, so that its default ground truth is the annotated PNGs."""
    split = tmp_path / "eigen_benchmark"
    split.mkdir()
    (split / "test_files.txt").write_text("".join(f"{line}\n" for line in lines))
    return split


def test_annotated_png_ground_truth_and_benchmark_protocol(tmp_path: Path) -> None:
    """Two 2 x 3 PNGs with values [[0, 256, 512], [1024, 0, 25600]] (frame 5, left camera) and all 2560
    (frame 7, right camera, image_03): the export is value / 256 = [[0, 1, 2], [4, 0, 100]] m and 10 m, 0 = no
    depth. The prediction disparities [[1, 1, 0.5], [0.25, 1, 0.01]] are depths [[1, 1, 2], [4, 1, 100]]
    (no resize, no median scaling). monodepth2's eigen_benchmark protocol scores every gt > 0 without the Garg
    crop: gt [1, 2, 4, 100] against the prediction clamped to 80, [1, 2, 4, 80]: abs_rel = (20 / 100) / 4 =
    0.05, sq_rel = (400 / 100) / 4 = 1, rmse = sqrt(400 / 4) = 10, a1 = 3/4 (100 / 80 = 1.25 is not < 1.25),
    a2 = 1. The second image (gt 10, prediction 10) is exact, so the means are half of those, a1 7/8, a2 1.
    The Eigen protocol would drop the 100 m pixel (gt < 80) and keep only the crop."""
    first = _write_annotated(tmp_path / "raw", 5, np.array([[0, 256, 512], [1024, 0, 25600]]))
    _write_annotated(tmp_path / "raw", 7, np.full((2, 3), 2560), camera="image_03")
    assert cv2.imread(str(first), cv2.IMREAD_UNCHANGED).dtype == np.uint16  # really a 16-bit PNG
    split = _benchmark_split(tmp_path, [f"{ANNOTATED_FOLDER} 5 l", f"{ANNOTATED_FOLDER} 7 r"])
    assert default_depth_source(split) == "annotated" and default_depth_source("eigen") == "lidar_x"

    out = export_gt_depths(tmp_path / "raw", split, progress=False)
    assert out == split / "gt_depths_annotated.npz" == default_gt_path(split)
    maps = load_gt_depths(out)
    np.testing.assert_array_equal(maps[0], np.array([[0, 1, 2], [4, 0, 100]], dtype=np.float32))
    np.testing.assert_array_equal(maps[1], np.full((2, 3), 10.0, dtype=np.float32))

    disps = np.stack([np.array([[1, 1, 0.5], [0.25, 1, 0.01]]), np.full((2, 3), 0.1)]).astype(np.float32)
    np.save(tmp_path / "disps.npy", disps)
    result = main(
        [
            "--data_path",
            str(tmp_path / "raw"),
            "--split",
            str(split),
            "--pred_disps",
            str(tmp_path / "disps.npy"),
            "--no_median_scaling",
        ]
    )
    assert result["depth_source"] == "annotated" and result["gt"] == str(out)
    metrics = result["metrics"]
    for name, expected in {"abs_rel": 0.025, "sq_rel": 0.5, "rmse": 5.0, "a1": 0.875, "a2": 1.0}.items():
        assert metrics[name] == pytest.approx(expected, rel=1e-6), name
    assert evaluation_protocol("annotated") == {"garg_crop": False, "cap_gt": False}
    eigen = evaluate_depth_maps(maps, disps, median_scaling=False, **evaluation_protocol("lidar_x"))
    assert eigen["abs_rel"] == pytest.approx(0.0, abs=1e-7)  # the 100 m pixel is not scored there


def test_annotated_png_errors_name_the_file(tmp_path: Path) -> None:
    """A missing PNG names its path before anything is written; an 8-bit PNG is refused with its mode."""
    split = _benchmark_split(tmp_path, [f"{ANNOTATED_FOLDER} 3 l"])
    missing = tmp_path / "raw" / ANNOTATED_FOLDER / "proj_depth" / "groundtruth" / "image_02" / "0000000003.png"
    with pytest.raises(FileNotFoundError, match=f"depth-annotated PNG of test line 0 .*{re.escape(str(missing))}"):
        export_gt_depths(tmp_path / "raw", split, progress=False)
    missing.parent.mkdir(parents=True)
    Image.fromarray(np.zeros((2, 3), dtype=np.uint8)).save(missing)
    with pytest.raises(ValueError, match=f"{re.escape(str(missing))}: expected a 16-bit .*mode L"):
        export_gt_depths(tmp_path / "raw", split, progress=False)
    assert not (split / "gt_depths_annotated.npz").exists()
