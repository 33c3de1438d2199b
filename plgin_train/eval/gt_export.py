"""Export the sparse ground-truth depth maps of a split's test lines: projected Velodyne scans or KITTI's
depth-annotated PNGs.

File format: one ``.npz`` (``np.savez_compressed``) holding one float32 (H, W) map per line of the split's
``test_files.txt``, under the keys ``"000000"``, ``"000001"``, ... in split order; no pickled objects.

``depth_source`` picks where the depth comes from; for the Velodyne sources two choices change the numbers
(:func:`plgin_train.data.calib.velodyne_to_depth_map`; FIDELITY.md, Evaluation):

* ``lidar_x`` (the default of every split but ``eigen_benchmark``) stores the Velodyne forward coordinate, as
  the legacy Eigen ground truth behind published numbers does; it is ~0.27 m more than the camera depth.
  ``camera_z`` stores the geometric depth along the rectified camera's optical axis.
* ``rounding``: ``monodepth2`` (default) shifts every point by the reference code's one pixel
  (``round(u) - 1``); ``round`` puts it at its nearest pixel.
* ``annotated`` (the default of ``eigen_benchmark``): KITTI's improved ground truth, the depth-annotated
  16-bit PNGs of the depth benchmark, ``depth = value / 256`` (0 = no depth), read from
  ``<data_path>/<date>/<drive>_sync/proj_depth/groundtruth/image_02|03/<frame:010d>.png`` (monodepth2
  ``export_gt_depth.py``: unzip ``data_depth_annotated.zip`` and move each drive's ``proj_depth`` into its
  raw drive folder). ``rounding`` does not apply. monodepth2 scores this ground truth with another mask
  (every ``gt > 0``, no Garg crop): see :func:`evaluation_protocol`.

Use the defaults to compare with published tables; ``camera_z`` + ``round`` to measure a model against
geometrically correct Velodyne ground truth. Non-default choices get their own default file name so that no
two ever overwrite each other.
"""

from __future__ import annotations

import argparse
import os
import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from PIL import Image
from tqdm import tqdm

from plgin_train.data.calib import Rounding, velodyne_to_depth_map
from plgin_train.data.splits import parse_line, read_split, resolve_split
from plgin_train.errors import add_debug_flag, one_line_errors

#: Where ground-truth depth comes from (module docstring).
GtSource = Literal["lidar_x", "camera_z", "annotated"]
GT_SOURCES = ("lidar_x", "camera_z", "annotated")
LEGACY_CHOICE = ("lidar_x", "monodepth2")
#: Splits whose reference ground truth is the depth-annotated PNGs (monodepth2's ``eigen_benchmark``).
ANNOTATED_SPLITS = ("eigen_benchmark",)
#: KITTI's depth PNGs store ``depth * 256`` as 16-bit integers.
ANNOTATED_DEPTH_SCALE = 256.0


def default_depth_source(split: str | Path) -> GtSource:
    """``annotated`` for a split folder named like one of ``ANNOTATED_SPLITS``, else ``lidar_x``."""
    return "annotated" if resolve_split(split).name in ANNOTATED_SPLITS else "lidar_x"


def evaluation_protocol(depth_source: GtSource) -> dict[str, bool]:
    """The keyword arguments of :func:`plgin_train.eval.depth.evaluate_depth_maps` that monodepth2's
    ``evaluate_depth.py`` uses with this ground truth.

    Velodyne GT (the Eigen split): the Garg crop and ``1e-3 < gt < 80``. Annotated GT (``eigen_benchmark``):
    every pixel with ``gt > 0``, no crop and no cap on the ground truth (the prediction is still clamped to
    [1e-3, 80]).
    """
    if depth_source not in GT_SOURCES:
        raise ValueError(f"unknown depth_source '{depth_source}' (expected one of {', '.join(GT_SOURCES)})")
    annotated = depth_source == "annotated"
    return {"garg_crop": not annotated, "cap_gt": not annotated}


def default_gt_path(split: str | Path, depth_source: GtSource | None = None, rounding: Rounding = "monodepth2") -> Path:
    """``<split folder>/gt_depths.npz`` for the legacy Velodyne choice, ``gt_depths_annotated.npz`` for the
    depth-annotated PNGs, else ``gt_depths_<source>_<rounding>.npz``.

    The split folder is ``splits/<name>`` for a split name, or the folder itself for a path; ``depth_source``
    None means :func:`default_depth_source`.
    """
    folder = resolve_split(split)
    depth_source = depth_source or default_depth_source(split)
    if depth_source == "annotated":
        return folder / "gt_depths_annotated.npz"
    if (depth_source, rounding) == LEGACY_CHOICE:
        return folder / "gt_depths.npz"
    return folder / f"gt_depths_{depth_source}_{rounding}.npz"


def velodyne_path(data_path: str | Path, folder: str, frame: int) -> Path:
    """``<data_path>/<folder>/velodyne_points/data/<frame:010d>.bin``."""
    return Path(data_path) / folder / "velodyne_points" / "data" / f"{frame:010d}.bin"


def annotated_path(data_path: str | Path, folder: str, frame: int, side: str) -> Path:
    """``<data_path>/<folder>/proj_depth/groundtruth/image_02|03/<frame:010d>.png`` (``l`` -> 02, ``r`` -> 03;
    monodepth2 always reads image_02, which is the same for its all-``l`` eigen_benchmark lines)."""
    camera = "image_02" if side == "l" else "image_03"
    return Path(data_path) / folder / "proj_depth" / "groundtruth" / camera / f"{frame:010d}.png"


def read_annotated_depth(path: str | Path) -> np.ndarray:
    """A depth-annotated KITTI PNG as (H, W) float32 metres: ``value / 256``, 0 where there is no depth.

    Raises:
        ValueError: the PNG is not a single-channel 16-bit image (the message names the file and its mode).
    """
    with Image.open(path) as image:
        mode = image.mode
        if mode not in ("I;16", "I;16B", "I"):
            raise ValueError(f"{path}: expected a 16-bit single-channel depth PNG, got PIL mode {mode}")
        values = np.asarray(image)
    return (values.astype(np.float64) / ANNOTATED_DEPTH_SCALE).astype(np.float32)


def export_gt_depths(
    data_path: str | Path,
    split: str | Path = "eigen",
    out: str | Path | None = None,
    depth_source: GtSource | None = None,
    rounding: Rounding = "monodepth2",
    progress: bool = True,
) -> Path:
    """Save each test line's ground truth: its Velodyne scan projected into its camera (``l`` -> 2, ``r`` -> 3),
    or its depth-annotated PNG.

    Args:
        data_path: KITTI raw root (``<date>/<date>_drive_<NNNN>_sync/...`` and per-date calibration).
        split: split name or folder; its ``test_files.txt`` is read.
        out: output ``.npz``; default :func:`default_gt_path`.
        depth_source: ``lidar_x``, ``camera_z`` or ``annotated`` (module docstring); None means
            :func:`default_depth_source` (``annotated`` for ``eigen_benchmark``).
        rounding: ``monodepth2`` or ``round`` (module docstring; Velodyne sources only).
        progress: show a tqdm bar.

    Returns:
        The written path.

    Raises:
        FileNotFoundError: a scan or PNG is missing (checked for all lines before reading any); names the path.
        ValueError: an unknown choice, or a PNG that is not 16-bit (named).
    """
    depth_source = depth_source or default_depth_source(split)
    if depth_source not in GT_SOURCES:
        raise ValueError(f"unknown depth_source '{depth_source}' (expected one of {', '.join(GT_SOURCES)})")
    if rounding not in ("monodepth2", "round"):
        raise ValueError(f"unknown rounding '{rounding}' (expected 'monodepth2' or 'round')")
    out = Path(out) if out is not None else default_gt_path(split, depth_source, rounding)
    annotated = depth_source == "annotated"
    samples = []
    for index, line in enumerate(read_split(split, "test")):
        folder, frame, side = parse_line(line)
        source = (
            annotated_path(data_path, folder, frame, side) if annotated else velodyne_path(data_path, folder, frame)
        )
        if not source.is_file():
            what = "depth-annotated PNG" if annotated else "Velodyne scan"
            raise FileNotFoundError(f"{what} of test line {index} ({line!r}) not found: {source}")
        calib_dir = Path(data_path) / Path(folder).parts[0]
        samples.append((calib_dir, source, 2 if side == "l" else 3))
    bar = tqdm(samples, desc=f"exporting {out.name}", unit="map", disable=not progress)
    maps = {
        f"{index:06d}": (
            read_annotated_depth(source)
            if annotated
            else velodyne_to_depth_map(calib_dir, source, cam, depth_source, rounding)
        )
        for index, (calib_dir, source, cam) in enumerate(bar)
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
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as error:  # truncated, corrupt or pickled
        raise ValueError(f"{path} is not a readable ground-truth .npz (truncated or corrupt: {error})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ValueError(
            f"{path} holds one array of shape {archive.shape}, not a ground-truth .npz archive of (H, W) maps "
            "keyed '000000', '000001', ... (scripts/export_gt_depth.py writes one)"
        )
    with archive:
        keys = sorted(archive.files)
        if keys == ["data"]:
            raise ValueError(
                f"{path} looks like monodepth2's pickled gt_depths.npz (one key 'data'); "
                "re-export it with scripts/export_gt_depth.py"
            )
        expected = [f"{index:06d}" for index in range(len(keys))]
        if keys != expected:
            raise ValueError(f"{path}: keys must be '000000'..'{len(keys) - 1:06d}' in order, got {keys[:5]}...")
        try:
            maps = [archive[key].astype(np.float32, copy=False) for key in keys]
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as error:
            raise ValueError(f"{path} is not a readable ground-truth .npz (truncated or corrupt: {error})") from None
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
    parser.add_argument(
        "--depth_source",
        choices=("lidar_x", "camera_z", "annotated"),
        default=None,
        help="lidar_x: Velodyne forward coordinate (legacy, published numbers; the default); "
        "camera_z: depth along the camera's optical axis; annotated: KITTI's depth PNGs "
        "(value / 256; the default for eigen_benchmark)",
    )
    parser.add_argument(
        "--rounding",
        choices=("monodepth2", "round"),
        default="monodepth2",
        help="Velodyne sources: monodepth2: the reference's round(u) - 1 pixel shift; round: nearest pixel",
    )
    add_debug_flag(parser)
    args = parser.parse_args(argv)
    with one_line_errors(args.debug):
        out = export_gt_depths(args.data_path, args.split, args.out, args.depth_source, args.rounding)
    print(f"wrote {out}")
    return out
