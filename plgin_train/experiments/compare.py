"""Compare configs over seeds, with error bars: every config x seed trained (or reused), evaluated, summarised.

``plgin-train compare --configs A B [C ...] --seeds 0,1,2 [--steps N] [--out DIR] [key=value ...]``

A config is a name under ``configs/`` without ``.yaml`` (``quickstart``, ``ablation/wcl_lambda0.1``) or a path
to a YAML file, optionally followed by overrides of that config only, separated by colons:
``quickstart_wcl:losses.2.weight=0.0:losses.2.n_iters=1`` (the weight-0 control); its label (the run folder and
the table row) is the whole text.

1. **Train** each config with each seed into ``<out>/runs/<label>/seed_<K>``: the config, the trailing
   ``key=value`` overrides (every config), the config's own overrides, then ``train.seed=K``,
   ``output.dir``, ``output.keep_checkpoints=1`` and, with ``--steps``, ``train.max_steps=N``. A finished run
   is reused (with its stored evaluation, ``evaluation.json``) and an interrupted one resumed with the
   trainer's exact resume (:func:`plgin_train.experiments.runs.train_or_resume`), so a comparison can span
   sessions.
2. **Evaluate** the newest checkpoint of each run as the trainer's ``eval.after_training`` does (the config's
   ``eval.split`` or ``data.split``, ground truth from its Velodyne scans, the Eigen protocol with median
   scaling), keeping every test image's metrics; the constant map (median-scaled) is scored on the same images.
3. **Summarise** into ``<out>/results.json`` and ``<out>/results.md``: per config the mean and the standard
   deviation over seeds (``ddof=1``) of each metric, of the constant map's Abs Rel and of the scale statistics;
   per pair of configs the paired difference ``B - A`` over the seeds both ran, with a 95 % interval from a
   two-stage bootstrap (:func:`paired_bootstrap`: seeds and test images resampled with replacement), and
   ``<out>/seeds.png``: each metric per seed per config (needs matplotlib).

Progress: the trainer's bars for every run and one line per finished run.

``--report_only`` trains nothing: it summarises the finished runs already under ``--out`` (a comparison that
spans sessions, read before its last runs end) and lists the missing ones in ``results.md`` and
``results.json`` (``missing``); pairs are taken over the seeds both configs have.
"""

from __future__ import annotations

import argparse
import itertools
import json
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from plgin_train.constants import METRIC_HEADERS
from plgin_train.device import DEVICE_CHOICES, resolve_device
from plgin_train.eval.depth import METRIC_NAMES
from plgin_train.experiments.runs import (
    checkpoint_step,
    finished_checkpoint,
    md_header,
    md_row,
    steps_overrides,
    train_or_resume,
)
from plgin_train.registry import ConfigError
from plgin_train.resources import CONFIGS_DIR

#: Scale statistics reported next to the metrics (see :func:`plgin_train.eval.depth.depth_range_fractions`).
SCALE_NAMES = ("median_scale", "scale_std", "at_min_depth", "at_max_depth")
#: Bootstrap replicates of :func:`paired_bootstrap`.
BOOTSTRAP_REPLICATES = 10_000
#: Coverage of the reported intervals.
INTERVAL_LEVEL = 0.95


# ------------------------------------------------------------------------------------------------ entries
@dataclass(frozen=True)
class Entry:
    """One compared config: ``label`` (the text given), its YAML file and its own overrides."""

    label: str
    config: Path
    overrides: tuple[str, ...]


def parse_entry(text: str, configs_dir: Path = CONFIGS_DIR) -> Entry:
    """``CONFIG[:key=value[:key=value ...]]`` -> :class:`Entry` (module docstring).

    Raises:
        FileNotFoundError: the config is neither a YAML file nor a name under ``configs_dir``.
        ValueError: an override without ``=``.
    """
    name, *overrides = text.split(":")
    bad = [o for o in overrides if "=" not in o]
    if bad:
        raise ValueError(f"--configs {text!r}: overrides must be key=value, got {bad[0]!r}")
    path = Path(name).expanduser()
    if not (path.suffix in (".yaml", ".yml") and path.is_file()):
        path = configs_dir / f"{name}.yaml"
        if not path.is_file():
            raise FileNotFoundError(f"--configs {text!r}: no config {name!r} (not a YAML file, nor {path})")
    return Entry(label=text, config=path, overrides=tuple(overrides))


def run_folder(out: Path, label: str, seed: int) -> Path:
    """``<out>/runs/<label>/seed_<seed>``, with characters other than ``[A-Za-z0-9._=-]`` of the label as ``_``."""
    return Path(out) / "runs" / re.sub(r"[^A-Za-z0-9._=-]", "_", label) / f"seed_{seed}"


# ------------------------------------------------------------------------------------------------ a run
#: Version of the stored ``evaluation.json``; a stored evaluation of another version is computed again.
EVALUATION_FORMAT = 3


def evaluate_checkpoint(checkpoint: Path, device: torch.device, batch_size: int = 8, progress: bool = True) -> dict:
    """Per-image Eigen metrics of a checkpoint on its config's test split, and of the constant map
    (:func:`plgin_train.eval.depth.evaluate_model_depth`).

    When ``<data.path>/synthetic_gt`` holds a moving-object mask for every test line
    (:func:`plgin_train.eval.depth.split_region_masks`), the moving and static pixels are also scored apart.

    Returns:
        ``metrics`` (the means, as :func:`plgin_train.eval.depth.evaluate_depth_maps` reports them, with its
        ``regions`` when there are masks, plus :func:`~plgin_train.eval.depth.depth_range_fractions`),
        ``per_image`` ({metric: N values}), ``regions_per_image`` ({region: {metric: N values}}, NaN where an
        image has no scored pixel in the region; with masks only), ``constant_per_image`` (the same for a
        constant prediction), ``constant_baseline`` (its means), ``steps``.
    """
    from plgin_train.eval.depth import evaluate_model_depth, split_region_masks
    from plgin_train.eval.predict import load_checkpoint_model

    model, cfg = load_checkpoint_model(checkpoint, device)
    split = cfg.eval.split or cfg.data.split
    regions = split_region_masks(cfg, split)
    metrics = evaluate_model_depth(
        model, cfg, split, device, batch_size, progress=progress, regions=regions, per_image=True
    )
    constant = metrics.pop("constant_baseline")
    per_image, regions_per_image = metrics.pop("per_image"), metrics.pop("regions_per_image", None)
    result = {
        "steps": checkpoint_step(checkpoint),
        "metrics": metrics,
        "per_image": per_image,
        "constant_baseline": {k: v for k, v in constant.items() if k != "per_image"},
        "constant_per_image": constant["per_image"],
    }
    if regions_per_image is not None:
        result["regions_per_image"] = regions_per_image
    return result


def cached_evaluation(checkpoint: Path, device: torch.device, batch_size: int = 8, progress: bool = True) -> dict:
    """:func:`evaluate_checkpoint`, stored as ``<run>/evaluation.json`` and reused while it names the same
    checkpoint file and :data:`EVALUATION_FORMAT` (a reused run is not predicted again; a resumed one is)."""
    cache = checkpoint.parent.parent / "evaluation.json"
    if cache.is_file():
        stored = json.loads(cache.read_text())
        if stored.get("checkpoint") == checkpoint.name and stored.get("format") == EVALUATION_FORMAT:
            return stored["result"]
    result = evaluate_checkpoint(checkpoint, device, batch_size, progress)
    cache.write_text(json.dumps({"checkpoint": checkpoint.name, "format": EVALUATION_FORMAT, "result": result}) + "\n")
    return result


# --------------------------------------------------------------------------------------------- statistics
def seed_mean_std(values: Sequence[float]) -> dict[str, float]:
    """Mean and sample standard deviation (``ddof=1``; 0 for a single seed) of per-seed values."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        raise ValueError("no values to summarise")
    std = float(np.std(values, ddof=1)) if values.size > 1 else 0.0
    return {"mean": float(np.mean(values)), "std": std}


def paired_bootstrap(
    a: np.ndarray,
    b: np.ndarray,
    replicates: int = BOOTSTRAP_REPLICATES,
    level: float = INTERVAL_LEVEL,
    seed: int = 0,
) -> dict[str, float]:
    """The mean paired difference ``b - a`` and its percentile interval by a two-stage bootstrap.

    ``d[s, i] = b[s, i] - a[s, i]`` is the difference on test image ``i`` of the runs with seed ``s`` (the same
    seeds and images for both). The estimate is ``mean(d)`` (= the mean over seeds of the per-seed differences
    of the image means). Each replicate draws ``S`` seeds and ``N`` images with replacement, independently (both
    are sources of variation: another seed trains another network, another test set has other images), and
    takes the mean of ``d`` over the drawn seeds x drawn images; the interval is the replicates'
    ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles. With one seed it is an image bootstrap only.

    Args:
        a, b: (S, N) per-seed, per-image values of one metric.
        replicates: number of bootstrap replicates.
        level: interval coverage.
        seed: seed of the resampling (the interval is reproducible).

    Returns:
        ``mean``, ``low``, ``high``, ``seeds`` (S) and ``images`` (N).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim != 2 or a.shape != b.shape or a.size == 0:
        raise ValueError(f"a and b must be non-empty (seeds, images) arrays of one shape, got {a.shape} and {b.shape}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    diff = b - a
    n_seeds, n_images = diff.shape
    rng = np.random.default_rng(seed)
    # A replicate's mean over drawn seeds x drawn images is c^T d w / (S N), with c and w the draw counts.
    seed_counts = rng.multinomial(n_seeds, np.full(n_seeds, 1.0 / n_seeds), size=replicates)
    image_counts = rng.multinomial(n_images, np.full(n_images, 1.0 / n_images), size=replicates)
    means = np.einsum("rs,si,ri->r", seed_counts, diff, image_counts) / (n_seeds * n_images)
    low, high = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return {"mean": float(diff.mean()), "low": float(low), "high": float(high), "seeds": n_seeds, "images": n_images}


def summarize(runs: dict[str, dict[int, dict]]) -> dict[str, Any]:
    """``results.json``'s ``configs`` and ``pairs`` from ``{label: {seed: evaluate_checkpoint(...)}}``.

    ``configs[label]``: ``seeds``, ``per_seed`` ({name: [value per seed]}: the metrics, ``constant_abs_rel``
    and the scale statistics), ``mean`` / ``std`` ({name: value}). ``pairs``: for each ordered pair of labels
    ``(A, B)`` (A before B in the command line) with common seeds, ``{metric: paired_bootstrap(A, B)}``.
    """
    configs: dict[str, dict] = {}
    for label, by_seed in runs.items():
        seeds = sorted(by_seed)
        per_seed = {name: [by_seed[s]["metrics"][name] for s in seeds] for name in (*METRIC_NAMES, *SCALE_NAMES)}
        per_seed["constant_abs_rel"] = [by_seed[s]["constant_baseline"]["abs_rel"] for s in seeds]
        stats = {name: seed_mean_std(values) for name, values in per_seed.items()}
        configs[label] = {
            "seeds": seeds,
            "steps": [by_seed[s]["steps"] for s in seeds],
            "per_seed": per_seed,
            "mean": {name: value["mean"] for name, value in stats.items()},
            "std": {name: value["std"] for name, value in stats.items()},
        }
        if all("regions" in by_seed[s]["metrics"] for s in seeds):
            configs[label]["regions"] = {
                region: _region_summary([by_seed[s]["metrics"]["regions"][region] for s in seeds])
                for region in by_seed[seeds[0]]["metrics"]["regions"]
            }
    pairs = []
    for first, second in itertools.combinations(runs, 2):
        common = sorted(set(runs[first]) & set(runs[second]))
        if not common:
            continue
        differences = {}
        for name in METRIC_NAMES:
            a = np.array([runs[first][s]["per_image"][name] for s in common])
            b = np.array([runs[second][s]["per_image"][name] for s in common])
            differences[name] = paired_bootstrap(a, b)
        pair = {"a": first, "b": second, "seeds": common, "difference": differences}
        if all("regions_per_image" in runs[label][s] for label in (first, second) for s in common):
            pair["regions"] = {
                region: _region_differences(
                    [runs[first][s]["regions_per_image"][region] for s in common],
                    [runs[second][s]["regions_per_image"][region] for s in common],
                )
                for region in runs[first][common[0]]["regions_per_image"]
            }
        pairs.append(pair)
    return {"configs": configs, "pairs": pairs}


def _region_summary(per_seed: Sequence[dict]) -> dict[str, Any]:
    """Mean / std over seeds of a region's metrics and ``log_bias`` (each seed's mean over the images with pixels
    in it)."""
    stats = {name: seed_mean_std([entry[name] for entry in per_seed]) for name in (*METRIC_NAMES, "log_bias")}
    return {
        "mean": {n: v["mean"] for n, v in stats.items()},
        "std": {n: v["std"] for n, v in stats.items()},
        "n_images": per_seed[0]["n_images"],
        "n_pixels": per_seed[0]["n_pixels"],
    }


def _region_differences(a: Sequence[dict], b: Sequence[dict]) -> dict[str, dict]:
    """:func:`paired_bootstrap` of each metric over the images that have pixels in the region (NaN in
    ``regions_per_image`` elsewhere; the masks and the ground truth are the same for every run, so the same
    images have them)."""
    differences = {}
    for name in METRIC_NAMES:
        first = np.array([entry[name] for entry in a], dtype=np.float64)
        second = np.array([entry[name] for entry in b], dtype=np.float64)
        keep = ~(np.isnan(first).any(axis=0) | np.isnan(second).any(axis=0))
        if not keep.any():
            raise ValueError("a region without a scored pixel in any test image")
        differences[name] = paired_bootstrap(first[:, keep], second[:, keep])
    return differences


# ------------------------------------------------------------------------------------------------ report
def format_markdown(summary: dict[str, Any], command: str = "") -> str:
    """``results.md``: the per-config table (mean ± std over seeds) and the paired differences with intervals."""
    lines = ["# Comparison over seeds", ""]
    if command:
        lines += [f"`{command}`", ""]
    names = [*METRIC_NAMES, "constant_abs_rel", *SCALE_NAMES]
    headers = [
        *(METRIC_HEADERS[m] for m in METRIC_NAMES),
        "const. Abs Rel",
        "median scale",
        "scale spread",
        "at min_depth",
        "at max_depth",
    ]
    lines += [
        "Mean ± standard deviation over seeds (per-image median scaling; scale = GT / prediction; "
        "'at min/max_depth': predicted pixels within 1 % of the network's depth bounds).",
        "",
    ]
    lines += md_header(["config", "seeds", "steps", *headers])
    for label, entry in summary["configs"].items():
        # One seed has no spread to show: its std would print as a misleading "± 0.000".
        spread = len(entry["seeds"]) > 1
        cells = [f"{entry['mean'][n]:.3f}" + (f" ± {entry['std'][n]:.3f}" if spread else "") for n in names]
        steps = sorted(set(entry["steps"]))
        lines.append(md_row([f"`{label}`", ",".join(map(str, entry["seeds"])), "/".join(map(str, steps)), *cells]))
    if summary["pairs"]:
        lines += [
            "",
            f"Paired difference B - A over the common seeds, with a {INTERVAL_LEVEL:.0%} interval "
            "(bootstrap over seeds and test images); an interval that excludes 0 is a difference "
            "the seeds and images resolve.",
            "",
        ]
        lines += md_header(["A", "B", "seeds", *(METRIC_HEADERS[m] for m in METRIC_NAMES)])
        for pair in summary["pairs"]:
            cells = []
            for name in METRIC_NAMES:
                d = pair["difference"][name]
                mark = "" if d["low"] <= 0 <= d["high"] else " *"
                cells.append(f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]{mark}")
            lines.append(md_row([f"`{pair['a']}`", f"`{pair['b']}`", ",".join(map(str, pair["seeds"])), *cells]))
        lines += ["", "`*`: the interval excludes 0."]
    lines += _format_regions(summary)
    per_seed = ["", "Per seed (Abs Rel / constant map's Abs Rel / median scale):", ""]
    for label, entry in summary["configs"].items():
        values = ", ".join(
            f"seed {s}: {a:.3f} / {c:.3f} / {m:.2f}"
            for s, a, c, m in zip(
                entry["seeds"],
                entry["per_seed"]["abs_rel"],
                entry["per_seed"]["constant_abs_rel"],
                entry["per_seed"]["median_scale"],
            )
        )
        per_seed.append(f"- `{label}`: {values}")
    if summary.get("missing"):
        per_seed += ["", "Not finished yet (left out above): " + ", ".join(f"`{m}`" for m in summary["missing"]) + "."]
    return "\n".join(lines + per_seed) + "\n"


#: The metrics of the per-region tables.
REGION_METRICS = ("abs_rel", "rmse", "a1")


def _format_regions(summary: dict[str, Any]) -> list[str]:
    """The per-region tables of :func:`format_markdown` (none without masks)."""
    configs = {label: entry for label, entry in summary["configs"].items() if "regions" in entry}
    if not configs:
        return []
    headers = [METRIC_HEADERS[m] for m in REGION_METRICS]
    lines = [
        "",
        "Per region (the test images' moving-object masks; each image keeps its whole-image median scale; "
        "a region's metric is the mean over the images with scored pixels in it; log bias: the mean of "
        "ln(scaled prediction / gt), above 0 where the region is predicted too far):",
        "",
        *md_header(["config", "region", "images", "pixels", *headers, "log bias"]),
    ]
    for label, entry in configs.items():
        spread = len(entry["seeds"]) > 1
        for region, stats in entry["regions"].items():
            cells = [
                f"{stats['mean'][m]:{'+' if m == 'log_bias' else ''}.3f}"
                + (f" ± {stats['std'][m]:.3f}" if spread else "")
                for m in (*REGION_METRICS, "log_bias")
            ]
            lines.append(md_row([f"`{label}`", region, str(stats["n_images"]), str(stats["n_pixels"]), *cells]))
    pairs = [pair for pair in summary["pairs"] if "regions" in pair]
    if pairs:
        lines += [
            "",
            "Paired difference B - A per region (same bootstrap as above, over the images with pixels in the region):",
            "",
            *md_header(["A", "B", "region", *headers]),
        ]
        for pair in pairs:
            for region, differences in pair["regions"].items():
                cells = []
                for name in REGION_METRICS:
                    d = differences[name]
                    mark = "" if d["low"] <= 0 <= d["high"] else " *"
                    cells.append(f"{d['mean']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]{mark}")
                lines.append(md_row([f"`{pair['a']}`", f"`{pair['b']}`", region, *cells]))
    return lines


def plot_seeds(summary: dict[str, Any], path: Path) -> bool:
    """One panel per metric: the value of each seed (points) and the mean (bar) of each config.

    Returns:
        False (nothing written) when matplotlib is missing.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return False
    labels = list(summary["configs"])
    figure = Figure(figsize=(3.2 * len(METRIC_NAMES), 3.6))
    FigureCanvasAgg(figure)
    for index, name in enumerate(METRIC_NAMES):
        axes = figure.add_subplot(1, len(METRIC_NAMES), index + 1)
        for x, label in enumerate(labels):
            entry = summary["configs"][label]
            axes.bar(x, entry["mean"][name], color="0.85", width=0.6)
            axes.scatter(np.full(len(entry["seeds"]), x), entry["per_seed"][name], color="tab:blue", s=14, zorder=3)
            for seed, value in zip(entry["seeds"], entry["per_seed"][name]):
                axes.annotate(str(seed), (x, value), textcoords="offset points", xytext=(4, 0), fontsize=6)
        if name == "abs_rel":
            constant = [summary["configs"][label]["mean"]["constant_abs_rel"] for label in labels]
            axes.axhline(float(np.mean(constant)), color="tab:red", linestyle="--", linewidth=1, label="constant map")
            axes.legend(fontsize=6)
        axes.set_xticks(range(len(labels)))
        axes.set_xticklabels(labels, rotation=30, ha="right", fontsize=6)
        axes.set_title(METRIC_HEADERS[name], fontsize=9)
        axes.grid(alpha=0.3, axis="y")
    figure.tight_layout()
    figure.savefig(str(path), dpi=110)
    return True


def write_report(summary: dict[str, Any], runs: dict[str, dict[int, dict]], out: Path, command: str = "") -> list[Path]:
    """``results.json`` (the summary and every run's metrics and per-image values), ``results.md`` and
    ``seeds.png`` (with matplotlib) in ``out``; returns the written paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    payload = {
        "command": command,
        **summary,
        "runs": {label: {str(s): r for s, r in by_seed.items()} for label, by_seed in runs.items()},
    }
    written = [out / "results.md", out / "results.json"]
    written[0].write_text(format_markdown(summary, command))
    written[1].write_text(json.dumps(payload, indent=1) + "\n")
    if plot_seeds(summary, out / "seeds.png"):
        written.append(out / "seeds.png")
    else:
        print("matplotlib is not installed: seeds.png skipped (pip install matplotlib)", flush=True)
    return written


# ------------------------------------------------------------------------------------------ command line
def parse_seeds(text: str) -> list[int]:
    """``0,1,2`` or ``0-4`` -> the seeds (an argparse type)."""
    try:
        if re.fullmatch(r"\d+-\d+", text):
            first, last = (int(v) for v in text.split("-"))
            seeds = list(range(first, last + 1))
        else:
            seeds = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seeds such as 0,1,2 or 0-4, got {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct seeds such as 0,1,2 or 0-4, got {text!r}")
    return seeds


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``plgin-train compare`` (``scripts/compare.py``)."""
    parser = argparse.ArgumentParser(
        description="Train every config with every seed (reusing finished runs), evaluate each on the test split "
        "and report means, standard deviations and paired differences with bootstrap intervals.",
        epilog="A config is a name under configs/ or a YAML path, optionally with its own overrides: "
        "quickstart_wcl:losses.2.weight=0.0. Trailing key=value pairs override every config.",
    )
    parser.add_argument("--configs", nargs="+", required=True, metavar="CONFIG", help="configs to compare")
    parser.add_argument("--seeds", type=parse_seeds, default=[0, 1, 2], help="train.seed values (default 0,1,2)")
    parser.add_argument(
        "--steps",
        type=int,
        help="train steps of every run, whatever the config's train.epochs (default: the config's length)",
    )
    parser.add_argument("--out", type=Path, default=Path("comparison"), help="output folder")
    parser.add_argument("--device", default="auto", help=DEVICE_CHOICES)
    parser.add_argument("--eval_batch_size", type=int, default=8, help="images per evaluation batch")
    parser.add_argument("--no_progress", action="store_true", help="no progress bars")
    parser.add_argument(
        "--report_only",
        action="store_true",
        help="train nothing: summarise the finished runs under --out and list the missing ones",
    )
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides for every run")
    return parser


def parse_arguments(argv: Sequence[str]) -> argparse.Namespace:
    """:func:`build_parser`'s arguments, options and overrides in any order; ``key=value`` items that
    ``--configs`` swallowed (``--configs A B train.lr=1e-3``) are overrides (a config's own overrides follow a
    colon: ``A:train.lr=1e-3``)."""
    args = build_parser().parse_intermixed_args(argv)
    own = [text for text in args.configs if "=" in text and ":" not in text.split("=", 1)[0]]
    args.configs = [text for text in args.configs if text not in own]
    args.overrides = own + list(args.overrides)
    if not args.configs:
        build_parser().error("--configs needs at least one config")
    return args


def run_overrides(args: argparse.Namespace, own: Sequence[str], seed: int, folder: Path) -> list[str]:
    """The overrides of one config x seed run: everyone's, the config's own, then seed, device, folder and length.
    With ``--steps`` the steps decide the length: ``train.epochs`` is lifted, else a config's epoch count (the
    quickstart's 20 epochs are 460 steps) would end the run early."""
    overrides = [
        *args.overrides,
        *own,
        f"train.seed={seed}",
        f"train.device={args.device}",
        f"output.dir={folder}",
        "output.keep_checkpoints=1",
    ]
    return overrides + steps_overrides(args.steps)


def main(argv: Sequence[str] | None = None) -> int:
    """``plgin-train compare``; returns the exit status (input errors print one line and return 1)."""
    arguments = list(sys.argv[1:] if argv is None else argv)
    args = parse_arguments(arguments)
    if args.steps is not None and args.steps < 1:
        print(f"error: --steps must be at least 1, got {args.steps}", file=sys.stderr)
        return 1
    bad = [o for o in args.overrides if "=" not in o]
    if bad:
        print(f"error: overrides must be key=value, got {bad[0]!r}", file=sys.stderr)
        return 1
    command = "plgin-train compare " + " ".join(arguments)
    runs: dict[str, dict[int, dict]] = {}
    missing: list[str] = []
    try:
        entries = [parse_entry(text) for text in args.configs]
        if len({e.label for e in entries}) != len(entries):
            raise ValueError("--configs lists a config twice")
        device = resolve_device(args.device, option="--device")
        for entry in entries:
            runs[entry.label] = {}
            for seed in args.seeds:
                folder = run_folder(args.out, entry.label, seed)
                overrides = run_overrides(args, entry.overrides, seed, folder)
                tick = time.perf_counter()
                if args.report_only:
                    checkpoint = finished_checkpoint(folder, args.steps)
                    if checkpoint is None:
                        missing.append(f"{entry.label} seed {seed}")
                        print(f"[{entry.label} seed {seed}] not finished under {folder}", flush=True)
                        continue
                else:
                    checkpoint = train_or_resume(
                        f"{entry.label} seed {seed}",
                        entry.config,
                        overrides,
                        folder,
                        args.steps,
                        progress=not args.no_progress,
                    )
                result = cached_evaluation(checkpoint, device, args.eval_batch_size, progress=not args.no_progress)
                runs[entry.label][seed] = result
                metrics = result["metrics"]
                print(
                    f"[{entry.label} seed {seed}] done: {result['steps']} steps, Abs Rel {metrics['abs_rel']:.3f} "
                    f"(constant map {result['constant_baseline']['abs_rel']:.3f}), RMSE {metrics['rmse']:.3f}, "
                    f"a1 {metrics['a1']:.3f}, median scale {metrics['median_scale']:.2f}, "
                    f"at min/max depth {metrics['at_min_depth']:.1%}/{metrics['at_max_depth']:.1%} "
                    f"({time.perf_counter() - tick:.0f} s)",
                    flush=True,
                )
    except (ConfigError, FileNotFoundError, ValueError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    runs = {label: by_seed for label, by_seed in runs.items() if by_seed}
    if not runs:
        print(f"error: no finished run under {args.out / 'runs'}", file=sys.stderr)
        return 1
    summary = summarize(runs)
    if missing:
        summary["missing"] = missing
    written = write_report(summary, runs, args.out, command)
    print(written[0].read_text())
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
