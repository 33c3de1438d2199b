"""Command line: ``python -m plgin_train --config FILE.yaml [dotted.key=value ...]``.

Exit status: 0 after training, 2 for a config error, 1 for any other anticipated error (a missing or corrupt
file, a bad calibration, a run stopped by non-finite steps; ``plgin_train.errors``), each reported as one
line on stderr; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import sys

from plgin_train.errors import INTERRUPTED_STATUS, USER_ERRORS, add_debug_flag, one_line
from plgin_train.registry import ConfigError

EPILOG = """\
overrides:
  Any config key can be set after the options as dotted.key=value; the value is parsed as YAML:
    train.lr=2e-4  train.batch_size=4  data.frame_ids=[0,-2,-1,1,2]  data.png=true
    model.depth.num_layers=50  losses.0.weight=0.5  output.dir=runs/try1
  List items are addressed by index (losses.0.weight). Unknown keys and wrong types are errors that
  name the key and the closest valid one. See plgin_train/config.py for every key and its default.

examples:
  python -m plgin_train --config configs/quickstart.yaml
  python -m plgin_train --config configs/monodepth2_wcl.yaml data.path=/data/kitti_raw
  python -m plgin_train --config configs/monodepth2.yaml --print-config train.batch_size=4
  torchrun --nproc_per_node=2 -m plgin_train --config configs/monodepth2.yaml train.device=cpu
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m plgin_train",
        description="Train self-supervised monocular depth and ego-motion (monodepth2, Zhou et al., "
        "vid2depth, Gordon et al.) with pluggable geometric consistency losses (WCL, ICP, depth consistency).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", required=True, help="YAML config file (see configs/)")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config as YAML and exit")
    parser.add_argument("--no-progress", action="store_true", help="disable progress bars")
    add_debug_flag(parser)
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="dotted config overrides")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_intermixed_args(argv)  # overrides may come before or after the flags
    from plgin_train.config import dump_config, load_config

    try:
        cfg = load_config(args.config, args.overrides)
    except ConfigError as error:
        if args.debug:
            raise
        print(f"config error: {one_line(error)}", file=sys.stderr)
        return 2
    if args.print_config:
        print(dump_config(cfg), end="")
        return 0
    from plgin_train.trainer import train

    try:
        results = train(cfg, progress=not args.no_progress)
    except USER_ERRORS as error:
        if args.debug:
            raise
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        if args.debug:
            raise
        print("interrupted (train.resume=auto continues from the last checkpoint)", file=sys.stderr)
        return INTERRUPTED_STATUS
    if "test" in results:
        from plgin_train.eval.depth import format_depth_row

        test = dict(results["test"])
        baseline = test.pop("constant_baseline", None)
        print(f"\ntest split depth metrics after {results['step']} steps ({test['n_images']} images, Eigen protocol):")
        print(format_depth_row(test))
        if baseline is not None:
            print("constant depth, median-scaled (the floor to beat):")
            print(format_depth_row(baseline))
    return 0
