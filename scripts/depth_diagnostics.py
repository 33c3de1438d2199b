"""Why a run scores what it scores: the depth evaluation of checkpoints next to its failure signals.

    python scripts/depth_diagnostics.py --checkpoint runs/<run>[/checkpoints/step_<N>.pt] [more ...]
                                        [--data_path DIR] [--split DIR] [--device cpu]

For every checkpoint, on its config's test split (or ``--data_path`` / ``--split``), one markdown row of:

* Abs Rel / a1 of the evaluated depth (the network's ``disp_to_depth``, what every tool of this project scores);
* Abs Rel / a1 had the raw sigmoid been inverted instead (``1 / sigmoid``, the test-time conversion before the
  fidelity fix): against the network's depth ``d`` that is ``d / (1 - d / max_depth)`` up to a global factor,
  so pixels near ``max_depth`` are pushed far away while the depth order is kept;
* the fractions of predicted pixels within 1 % of ``min_depth`` / ``max_depth``, and the predicted depth's
  median over ``max_depth`` (how close the bulk of the prediction sits to the upper bound);
* Spearman's rank correlation of prediction and ground truth (mean over images): the depth order, which no
  monotone conversion changes;
* the top-to-bottom ratio: median predicted depth of the top third of the scored pixels' rows over that of the
  bottom third, next to the same ratio of the ground truth (the far field "drifting away").

Only ``resnet_depth`` networks (sigmoid disparity between ``min_depth`` and ``max_depth``) have the raw sigmoid
column; other networks show "-" there.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plgin_train.errors import add_debug_flag, one_line_errors  # noqa: E402
from plgin_train.eval.depth import (  # noqa: E402
    MAX_DEPTH,
    MIN_DEPTH,
    depth_bounds,
    depth_range_fractions,
    evaluate_depth_maps,
    garg_crop_mask,
)
from plgin_train.eval.predict import load_checkpoint_model, predict_split_disparities, resolve_checkpoint  # noqa: E402


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation of two 1-D arrays (Pearson correlation of their ranks, ties averaged)."""

    def ranks(x: np.ndarray) -> np.ndarray:
        order = np.argsort(x, kind="mergesort")
        ranked = np.empty(len(x), dtype=np.float64)
        ranked[order] = np.arange(len(x), dtype=np.float64)
        # average the ranks of tied values
        values, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
        sums = np.bincount(inverse, weights=ranked)
        return (sums / counts)[inverse]

    ra, rb = ranks(a), ranks(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    denominator = np.sqrt((ra * ra).sum() * (rb * rb).sum())
    return float((ra * rb).sum() / denominator) if denominator > 0 else 0.0


def resize_like_evaluator(disp: np.ndarray, height: int, width: int) -> np.ndarray:
    """A disparity (h, w) resized to (height, width) bilinearly with OpenCV, as ``evaluate_depth_maps`` does."""
    return cv2.resize(disp.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR).astype(np.float64)


def order_statistics(gts: list[np.ndarray], disps: np.ndarray) -> dict[str, float]:
    """Mean Spearman correlation and the predicted / true top-to-bottom depth ratios over images."""
    correlations, pred_ratios, gt_ratios = [], [], []
    for gt, disp in zip(gts, disps):
        height, width = gt.shape
        depth = 1.0 / resize_like_evaluator(disp, height, width)
        mask = (gt > MIN_DEPTH) & (gt < MAX_DEPTH) & garg_crop_mask(height, width)
        rows = np.nonzero(mask)[0]
        if rows.size < 3:
            continue
        correlations.append(spearman(depth[mask], gt[mask]))
        low, high = np.quantile(rows, [1 / 3, 2 / 3])
        top, bottom = mask & (np.arange(height)[:, None] <= low), mask & (np.arange(height)[:, None] >= high)
        if top.any() and bottom.any():
            pred_ratios.append(np.median(depth[top]) / np.median(depth[bottom]))
            gt_ratios.append(np.median(gt[top]) / np.median(gt[bottom]))
    return {
        "spearman": float(np.mean(correlations)),
        "top_bottom_pred": float(np.median(pred_ratios)),
        "top_bottom_gt": float(np.median(gt_ratios)),
    }


def diagnose(checkpoint: str, device: str, data_path: str | None, split: str | None) -> dict[str, float | str]:
    """The row of one checkpoint (see the module docstring)."""
    path = resolve_checkpoint(checkpoint)
    model, cfg = load_checkpoint_model(path, device)
    split = split or cfg.eval.split or cfg.data.split
    disps, gts = predict_split_disparities(
        model, cfg, split, device, progress=False, data_path=data_path, load_depth=True
    )
    net = model.depth_net
    min_depth, max_depth = depth_bounds(net)
    depths = 1.0 / disps
    row: dict[str, float | str] = {"checkpoint": str(path)}
    evaluated = evaluate_depth_maps(gts, disps)
    row.update(abs_rel=evaluated["abs_rel"], a1=evaluated["a1"])
    if hasattr(net, "min_depth") and hasattr(net, "max_depth"):
        # invert disp_to_depth: depth = 1 / (1/max + (1/min - 1/max) sigmoid)
        sigmoid = (disps - 1.0 / max_depth) / (1.0 / min_depth - 1.0 / max_depth)
        raw = evaluate_depth_maps(gts, np.clip(sigmoid, 1e-12, None))
        row.update(raw_abs_rel=raw["abs_rel"], raw_a1=raw["a1"])
    row.update(depth_range_fractions(depths, min_depth, max_depth))
    row["median_over_max"] = float(np.median(depths) / max_depth)
    row.update(order_statistics(gts, disps))
    return row


def format_row(row: dict) -> str:
    def number(key: str, digits: int = 3) -> str:
        return f"{row[key]:.{digits}f}" if key in row else "-"

    return (
        f"| {row['checkpoint']} | {number('abs_rel')} / {number('a1')} | {number('raw_abs_rel')} / "
        f"{number('raw_a1')} | {row['at_min_depth']:.1%} / {row['at_max_depth']:.1%} | "
        f"{number('median_over_max')} | {number('spearman')} | {number('top_bottom_pred', 2)} "
        f"(GT {number('top_bottom_gt', 2)}) |"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--checkpoint", nargs="+", required=True, help="run folders or checkpoint files")
    parser.add_argument("--data_path", default=None, help="data root (default: each checkpoint's config)")
    parser.add_argument("--split", default=None, help="split folder with test_files.txt (default: the config's)")
    parser.add_argument("--device", default="cpu")
    add_debug_flag(parser)
    args = parser.parse_args(argv)
    with one_line_errors(args.debug):
        print(
            "| checkpoint | Abs Rel / a1 | Abs Rel / a1 with 1 / sigmoid | at min / max depth | "
            "median depth / max_depth | Spearman | top / bottom depth |"
        )
        print("|---|---|---|---|---|---|---|")
        for checkpoint in args.checkpoint:
            print(format_row(diagnose(checkpoint, args.device, args.data_path, args.split)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
