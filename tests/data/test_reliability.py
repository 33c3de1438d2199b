"""Bad dataset input is rejected at construction, naming the file, line or key."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from plgin_train.config import load_config
from plgin_train.data.build import build_dataset
from plgin_train.data.calib import CalibrationError, read_odometry_poses
from plgin_train.data.splits import SplitLineError, parse_line
from tests.data.test_kitti import calib_entry, calibration_variant, image_file, raw_dataset

DATE = "2011_09_26"


@pytest.fixture(scope="module")
def raw_lines(synthetic_raw_root: Path) -> list[str]:
    """Training lines whose neighbours (frame ids -1, 0, 1) all exist."""
    text = (synthetic_raw_root / "splits" / "train_files.txt").read_text()
    return [line for line in text.splitlines() if line.strip()]


@pytest.mark.parametrize(
    ("column", "value", "match"),
    [
        (0, float("nan"), r"key 'P_rect_02' holds non-finite values"),  # the segfault reproduction
        (0, 0.0, r"key 'P_rect_02': not a camera matrix: fx = 0"),
        (5, -1.0, r"key 'P_rect_02': not a camera matrix: fx = .*, fy = -1"),
        (10, 0.0, r"key 'P_rect_02': not a pinhole projection: the last row of K is \[0.0, 0.0, 0.0\]"),
    ],
)
def test_bad_projection_is_rejected_at_construction(
    synthetic_raw_root: Path, raw_lines: list[str], tmp_path: Path, column: int, value: float, match: str
) -> None:
    """P_rect_02 is 3x4 row-major: column 0 is fx, 5 is fy, 10 is K[2, 2]; NaN, fx = 0, fy < 0 or a zero last row
    (singular K) must fail when the dataset is built, naming the calibration file and the key."""
    values = calib_entry(synthetic_raw_root / DATE / "calib_cam_to_cam.txt", "P_rect_02")
    values[column] = value
    root = calibration_variant(synthetic_raw_root, tmp_path, DATE, "P_rect_02", values)
    calib_path = root / DATE / "calib_cam_to_cam.txt"
    with pytest.raises(CalibrationError, match=re.escape(str(calib_path)) + ".*" + match):
        raw_dataset(root, raw_lines[:2])


def test_non_numeric_calibration_value_names_the_line(
    synthetic_raw_root: Path, raw_lines: list[str], tmp_path: Path
) -> None:
    """A typo in a number used to be skipped and reported as a missing key; now the line is named."""
    values = calib_entry(synthetic_raw_root / DATE / "calib_cam_to_cam.txt", "P_rect_02")
    values[0] = 720.0  # the variant must differ from the fixture; this number is then mistyped
    root = calibration_variant(synthetic_raw_root, tmp_path, DATE, "P_rect_02", values)
    calib_path = root / DATE / "calib_cam_to_cam.txt"
    lines = calib_path.read_text().splitlines()
    number = next(i for i, line in enumerate(lines, 1) if line.startswith("P_rect_02:"))
    lines[number - 1] = lines[number - 1].replace(f"{720.0:.12e}", "7.2e+02x", 1)
    calib_path.write_text("\n".join(lines) + "\n")
    expected = (
        rf"{re.escape(str(calib_path))} line {number}: key 'P_rect_02' holds a value that is not a number: .*7.2e\+02x"
    )
    with pytest.raises(CalibrationError, match=expected):
        raw_dataset(root, raw_lines[:2])


def test_split_line_error_names_file_line_and_text(synthetic_raw_root: Path, tmp_path: Path) -> None:
    """Line 3 of the file (after a blank line 2) has a frame that is not an integer."""
    split = tmp_path / "split"
    split.mkdir()
    good = (synthetic_raw_root / "splits" / "train_files.txt").read_text().splitlines()[0]
    (split / "train_files.txt").write_text(f"{good}\n\n{good.split()[0]} 12a l\n")
    cfg = load_config(None, [f"data.path={synthetic_raw_root}", f"data.split={split}", "data.png=true"])
    expected = (
        rf"{re.escape(str(split / 'train_files.txt'))} line 3: '{good.split()[0]} 12a l': "
        r"the frame must be an integer, got '12a'"
    )
    with pytest.raises(SplitLineError, match=expected):
        build_dataset(cfg.data, "train", is_train=True)
    # A dataset-specific format error (kitti_raw wants <date>/<drive>) is located the same way.
    (split / "train_files.txt").write_text(f"{good}\n\n\n2011_09_26_drive_0001_sync 3 l\n")
    with pytest.raises(SplitLineError, match=r"train_files.txt line 4: malformed kitti_raw split line"):
        build_dataset(cfg.data, "train", is_train=True)


def test_parse_line_messages() -> None:
    assert parse_line("a/b 7") == ("a/b", 7, "l")
    with pytest.raises(ValueError, match=r"'a/b x l': the frame must be an integer, got 'x'"):
        parse_line("a/b x l")
    with pytest.raises(ValueError, match=r"'a/b 1 l extra': expected '<folder> <frame> \[l\|r\]', got 4 fields"):
        parse_line("a/b 1 l extra")


def test_missing_image_counted_once(synthetic_raw_root: Path, raw_lines: list[str], tmp_path: Path) -> None:
    """With frame ids (0, -1, 1), the image of frame k is used by the lines of frames k - 1, k and k + 1: deleting
    it breaks 3 lines but is 1 missing file, listed once."""
    root = tmp_path / "raw"
    shutil.copytree(synthetic_raw_root, root)
    folder, frame, side = raw_lines[0].split()
    lines = [f"{folder} {int(frame) + k} {side}" for k in range(3)]
    deleted = image_file(root, "raw", folder, int(frame) + 1, side)
    deleted.unlink()
    with pytest.raises(FileNotFoundError) as caught:
        raw_dataset(root, lines)
    message = str(caught.value)
    assert message.startswith("3 of 3 split lines reference missing files (1 distinct missing files")
    assert message.count(str(deleted)) == 1


def test_odometry_poses_with_text_or_nan_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "09.txt"
    eye = "1 0 0 0 0 1 0 0 0 0 1 0"
    path.write_text(f"{eye}\n1 0 0 a 0 1 0 0 0 0 1 0\n")
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))}: expected 12 numbers per line"):
        read_odometry_poses(path)
    path.write_text(f"{eye}\n{eye}\n1 0 0 nan 0 1 0 0 0 0 1 0\n")
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))} line 3: non-finite pose values"):
        read_odometry_poses(path)
    path.write_text(f"{eye}\n")
    np.testing.assert_array_equal(read_odometry_poses(path)[0], np.eye(4))
