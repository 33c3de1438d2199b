"""Command line: ``plgin-train --config FILE_OR_NAME [dotted.key=value ...]`` (same as ``python -m plgin_train``),
and ``plgin-train <tool> ...`` for the other tools (``TOOLS``).

Exit status: 0 after training, 2 for a config error, 1 for any other anticipated error (a missing or corrupt
file, a bad calibration, a run stopped by non-finite steps; ``plgin_train.errors``), each reported as one
line on stderr; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from plgin_train.errors import INTERRUPTED_STATUS, USER_ERRORS, add_debug_flag, one_line
from plgin_train.registry import ConfigError

#: ``plgin-train <tool> ...`` -> (module, what it does); each module has ``main(argv)``.
TOOLS = {
    "download": ("plgin_train.data.download", "download and extract KITTI raw / odometry archives"),
    "prepare": ("plgin_train.data.prepare", "convert images to JPEG and/or write a resized cache"),
    "check": ("plgin_train.data.check", "report missing or unreadable files of a split"),
    "synthetic": ("plgin_train.data.synthetic", "generate synthetic KITTI-format data"),
    "export_gt_depth": ("plgin_train.eval.gt_export", "export a split's ground-truth depth from Velodyne scans"),
    "evaluate_depth": ("plgin_train.eval.depth", "Eigen-protocol depth evaluation"),
    "evaluate_pose": ("plgin_train.eval.pose", "ATE on KITTI odometry snippets"),
    "predict": ("plgin_train.eval.predict", "depth for your own images"),
    "reproduce": ("plgin_train.experiments.reproduce", "train and evaluate paper table rows"),
    "compare": ("plgin_train.experiments.compare", "compare configs over seeds"),
}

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

--config takes a file or a bare config name (monodepth2_wcl, ablation/wcl_lambda0.5): the repository's
configs/ in a checkout, else the copies installed with the package.

tools (plgin-train TOOL --help, or python -m plgin_train TOOL):
""" + "".join(f"  {name:<16} {about}\n" for name, (_, about) in TOOLS.items())


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="plgin-train",
        description="Train self-supervised monocular depth and ego-motion (monodepth2, Zhou et al., "
        "vid2depth, Gordon et al.) with pluggable geometric consistency losses (WCL, ICP, depth consistency).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", required=True, help="YAML config file or config name (see configs/)")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config as YAML and exit")
    parser.add_argument("--no-progress", action="store_true", help="disable progress bars")
    add_debug_flag(parser)
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="dotted config overrides")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``plgin-train``: a tool when the first argument names one (``TOOLS``), else training."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in TOOLS:
        module, _ = TOOLS[argv[0]]
        result = importlib.import_module(module).main(argv[1:])
        return result if isinstance(result, int) else 0  # the evaluation tools return their metrics
    return train_main(argv)


def train_main(argv: list[str]) -> int:
    """Train (or ``--print-config``) from a config; 0 on success, 1 on a run error, 2 on a config error."""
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
