"""Synthetic KITTI-format data: a procedural street rendered into the exact raw and odometry layouts.

The command line of ``python -m plgin_train.data.synthetic`` (see the package docstring)."""

from __future__ import annotations

import argparse
import sys

from plgin_train.data.synthetic.scene import SyntheticDataError
from plgin_train.data.synthetic.writers import generate_odom, generate_raw
from plgin_train.errors import USER_ERRORS, add_debug_flag, one_line


def main(argv: list[str] | None = None) -> int:
    """Command line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m plgin_train.data.synthetic", description=__doc__.split("\n")[0])
    parser.add_argument("kind", choices=("raw", "odom"), help="KITTI raw or odometry layout")
    parser.add_argument("--out", required=True, help="output folder (absent or empty)")
    parser.add_argument("--height", type=int, default=192, help="image height of the 2011_09_26 drives")
    parser.add_argument("--width", type=int, default=640, help="image width of the 2011_09_26 drives")
    parser.add_argument("--drives", type=int, default=3, help="drives (raw) or sequences (odom)")
    parser.add_argument("--frames", type=int, default=60, help="frames per drive")
    parser.add_argument(
        "--dates",
        type=int,
        default=2,
        help="recording dates (1-5), each with its own image size and calibration; drives cycle through them",
    )
    parser.add_argument("--test-drives", type=int, default=1, help="the last N drives are the test split")
    parser.add_argument("--moving-cars", type=int, default=0, help="cars per drive driving along the street")
    parser.add_argument(
        "--exposure",
        type=float,
        default=0.0,
        help="per-frame exposure gain amplitude in [0, 0.5] (images only); 0 = off",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier output of this generator")
    parser.add_argument("--no-progress", action="store_true")
    add_debug_flag(parser)
    args = parser.parse_args(argv)
    generate = generate_raw if args.kind == "raw" else generate_odom
    count = {"n_drives" if args.kind == "raw" else "n_sequences": args.drives}
    try:
        root = generate(
            args.out,
            height=args.height,
            width=args.width,
            n_frames=args.frames,
            seed=args.seed,
            workers=args.workers,
            progress=not args.no_progress,
            overwrite=args.overwrite,
            n_dates=args.dates,
            n_test_drives=args.test_drives,
            moving_cars=args.moving_cars,
            exposure=args.exposure,
            **count,
        )
    except SyntheticDataError as error:
        if args.debug:
            raise
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 2
    except USER_ERRORS as error:  # e.g. an output folder that cannot be written
        if args.debug:
            raise
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 1
    print(root)
    return 0
