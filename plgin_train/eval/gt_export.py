"""Export the sparse ground-truth depth maps of a split's test lines from the raw Velodyne scans.

File format: one ``.npz`` (``np.savez_compressed``) holding one float32 (H, W) map per line of the split's
``test_files.txt``, under the keys ``"000000"``, ``"000001"``, ... in split order; no pickled objects.

Two choices change the numbers (REFERENCE.md section 6, :func:`plgin_train.data.calib.velodyne_to_depth_map`):

* ``depth_source``: ``lidar_x`` (default) stores the Velodyne forward coordinate, as the legacy Eigen ground
  truth behind published numbers does; it is ~0.27 m more than the camera depth. ``camera_z`` stores the
  geometric depth along the rectified camera's optical axis.
* ``rounding``: ``monodepth2`` (default) shifts every point by the reference code's one pixel
  (``round(u) - 1``); ``round`` puts it at its nearest pixel.

Use the defaults to compare with published tables; ``camera_z`` + ``round`` to measure a model against
geometrically correct ground truth. Non-default choices get their own default file name so that the two
never overwrite each other.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from plgin_train.data.calib import DepthSource, Rounding, velodyne_to_depth_map
from plgin_train.data.splits import parse_line, read_split, resolve_split

LEGACY_CHOICE = ("lidar_x", "monodepth2")


def default_gt_path(
    split: str | Path, depth_source: DepthSource = "lidar_x", rounding: Rounding = "monodepth2"
) -> Path:
    """``<split folder>/gt_depths.npz`` for the legacy choice, else ``gt_depths_<source>_<rounding>.npz``.

    The split folder is ``splits/<name>`` for a split name, or the folder itself for a path.
    """
    folder = resolve_split(split)
    if (depth_source, rounding) == LEGACY_CHOICE:
        return folder / "gt_depths.npz"
    return folder / f"gt_depths_{depth_source}_{rounding}.npz"


def velodyne_path(data_path: str | Path, folder: str, frame: int) -> Path:
    """``<data_path>/<folder>/velodyne_points/data/<frame:010d>.bin``."""
    return Path(data_path) / folder / "velodyne_points" / "data" / f"{frame:010d}.bin"


def export_gt_depths(
    data_path: str | Path,
    split: str | Path = "eigen",
    out: str | Path | None = None,
    depth_source: DepthSource = "lidar_x",
    rounding: Rounding = "monodepth2",
    progress: bool = True,
) -> Path:
    """Project each test line's Velodyne scan into its camera (``l`` -> 2, ``r`` -> 3) and save the maps.

    Args:
        data_path: KITTI raw root (``<date>/<date>_drive_<NNNN>_sync/...`` and per-date calibration).
        split: split name or folder; its ``test_files.txt`` is read.
        out: output ``.npz``; default :func:`default_gt_path`.
        depth_source: ``lidar_x`` or ``camera_z`` (module docstring).
        rounding: ``monodepth2`` or ``round`` (module docstring).
        progress: show a tqdm bar.

    Returns:
        The written path.

    Raises:
        FileNotFoundError: a scan is missing (checked for all lines before projecting any); names the path.
    """
    if depth_source not in ("lidar_x", "camera_z"):
        raise ValueError(f"unknown depth_source '{depth_source}' (expected 'lidar_x' or 'camera_z')")
    if rounding not in ("monodepth2", "round"):
        raise ValueError(f"unknown rounding '{rounding}' (expected 'monodepth2' or 'round')")
    out = Path(out) if out is not None else default_gt_path(split, depth_source, rounding)
    samples = []
    for index, line in enumerate(read_split(split, "test")):
        folder, frame, side = parse_line(line)
        scan = velodyne_path(data_path, folder, frame)
        if not scan.is_file():
            raise FileNotFoundError(f"Velodyne scan of test line {index} ({line!r}) not found: {scan}")
        calib_dir = Path(data_path) / Path(folder).parts[0]
        samples.append((calib_dir, scan, 2 if side == "l" else 3))
    maps = {
        f"{index:06d}": velodyne_to_depth_map(calib_dir, scan, cam, depth_source, rounding)
        for index, (calib_dir, scan, cam) in enumerate(
            tqdm(samples, desc=f"exporting {out.name}", unit="scan", disable=not progress)
        )
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    # Written next to the target and renamed, so an interrupted export never leaves a truncated file behind.
    partial = out.with_name(out.name + ".partial")
    with open(partial, "wb") as handle:
        np.savez_compressed(handle, **maps)
    os.replace(partial, out)
    return out


def load_gt_depths(path: str | Path) -> list[np.ndarray]:
    """Read an export of :func:`export_gt_depths`: the (H, W) float32 maps in split order."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ground-truth depth file not found: {path}")
    with np.load(path, allow_pickle=False) as archive:
        keys = sorted(archive.files)
        if keys == ["data"]:
            raise ValueError(
                f"{path} looks like monodepth2's pickled gt_depths.npz (one key 'data'); "
                "re-export it with scripts/export_gt_depth.py"
            )
        expected = [f"{index:06d}" for index in range(len(keys))]
        if keys != expected:
            raise ValueError(f"{path}: keys must be '000000'..'{len(keys) - 1:06d}' in order, got {keys[:5]}...")
        maps = [archive[key].astype(np.float32, copy=False) for key in keys]
    for key, depth in zip(keys, maps):
        if depth.ndim != 2:
            raise ValueError(f"{path}: map '{key}' has shape {depth.shape}, expected (H, W)")
    return maps


def main(argv: Sequence[str] | None = None) -> Path:
    """``plgin-train export_gt_depth`` / ``scripts/export_gt_depth.py``: export, print the written path."""
    parser = argparse.ArgumentParser(prog="plgin-train export_gt_depth", description=__doc__.splitlines()[0])
    parser.add_argument("--data_path", type=Path, required=True, help="KITTI raw root")
    parser.add_argument("--split", default="eigen", help="split name under splits/ or a split folder")
    parser.add_argument("--out", type=Path, help="output .npz (default: next to the split's test_files.txt)")
    parser.add_argument("--depth_source", choices=("lidar_x", "camera_z"), default="lidar_x",
                        help="lidar_x: Velodyne forward coordinate (legacy, published numbers); "
                             "camera_z: depth along the camera's optical axis")
    parser.add_argument("--rounding", choices=("monodepth2", "round"), default="monodepth2",
                        help="monodepth2: the reference's round(u) - 1 pixel shift; round: nearest pixel")
    args = parser.parse_args(argv)
    try:
        out = export_gt_depths(args.data_path, args.split, args.out, args.depth_source, args.rounding)
    except (ValueError, FileNotFoundError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    print(f"wrote {out}")
    return out
