"""Export a split's sparse ground-truth depth maps from KITTI raw Velodyne scans or depth-annotated PNGs.

``python scripts/export_gt_depth.py --data_path KITTI_RAW --split eigen [--out FILE]
[--depth_source lidar_x|camera_z|annotated] [--rounding monodepth2|round]``

The defaults (``lidar_x``, ``monodepth2``) reproduce the legacy Eigen ground truth behind published numbers;
``camera_z`` with ``round`` gives geometrically correct depth; ``annotated`` (the default of
``--split eigen_benchmark``) reads KITTI's improved ground truth, the 16-bit PNGs under each drive's
``proj_depth/groundtruth/image_02`` (value / 256), as monodepth2 does (see ``plgin_train/eval/gt_export.py``).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from plgin_train.eval.gt_export import export_gt_depths


def main(argv: Sequence[str] | None = None) -> Path:
    """Parse the arguments, export, print the written path."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data_path", type=Path, required=True, help="KITTI raw root")
    parser.add_argument("--split", default="eigen", help="split name under splits/ or a split folder")
    parser.add_argument("--out", type=Path, help="output .npz (default: next to the split's test_files.txt)")
    parser.add_argument("--depth_source", choices=("lidar_x", "camera_z", "annotated"), default=None,
                        help="lidar_x: Velodyne forward coordinate (legacy, published numbers; the default); "
                             "camera_z: depth along the camera's optical axis; annotated: KITTI's depth PNGs "
                             "(value / 256; the default for eigen_benchmark)")
    parser.add_argument("--rounding", choices=("monodepth2", "round"), default="monodepth2",
                        help="Velodyne sources: monodepth2: the reference's round(u) - 1 pixel shift; "
                             "round: nearest pixel")
    args = parser.parse_args(argv)
    try:
        out = export_gt_depths(args.data_path, args.split, args.out, args.depth_source, args.rounding)
    except (ValueError, FileNotFoundError) as exc:
        raise SystemExit(f"error: {exc}") from exc
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()
