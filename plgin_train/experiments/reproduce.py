"""Reproduce rows of the paper's tables: train (or reuse) each row's config, evaluate it, compare with the paper.

``plgin-train reproduce --rows monodepth2_416x128,monodepth2_416x128_wcl --kitti_raw DIR --kitti_odom DIR
[--steps N] [--out reproduction] [--synthetic] [--device auto] [key=value ...]``

A *row* is a config name: the path under ``configs/`` without ``.yaml`` (``monodepth2_416x128_wcl``,
``ablation/wcl_lambda0.1``); the paper's numbers for it are in ``paper_results.yaml`` (Tables 1-3). Per row:

1. **Train** with :class:`plgin_train.trainer.Trainer` (:func:`plgin_train.experiments.runs.train_or_resume`):
   the row's config, ``data.path`` set to the dataset (``kitti_raw`` rows: ``--kitti_raw``, ``kitti_odom`` rows:
   ``--kitti_odom``), ``output.keep_checkpoints = 1``, the trailing ``key=value`` overrides, then
   ``output.dir = <out>/<row>`` and, with ``--steps``, ``train.max_steps = N`` whatever the config's
   ``train.epochs`` (:func:`plgin_train.experiments.runs.steps_overrides`). A run folder that already has a
   checkpoint is reused: as it is when it holds ``N`` steps (or, without ``--steps``, when its ``metrics.json``
   says training finished), otherwise training resumes from it (``train.resume=auto``).
2. **Evaluate** the newest checkpoint. Depth rows (``kitti_raw``): the Eigen protocol
   (:func:`plgin_train.eval.depth.evaluate_depth_maps`) on the config's ``eval.split`` (``eigen``) against the
   exported legacy ground truth ``gt_depths.npz`` (LiDAR x, monodepth2 rounding: the numbers published tables
   use; exported on first use by :mod:`plgin_train.eval.gt_export`; an ``eigen_benchmark`` split is scored
   against the depth-annotated PNGs with monodepth2's protocol for them). Pose rows (``kitti_odom``): ATE over
   5-frame snippets on sequences 09 and 10 (:func:`plgin_train.eval.pose.evaluate_pose_snippets`; Zhou et al.'s
   5-frame network predicts each snippet directly, pairwise networks chain their 4 pair predictions).
3. **Report** ``<out>/results.md`` (our numbers next to the paper's), ``<out>/results.json`` and
   ``<out>/figure1.png`` (Sq Rel against RMSE log, as the paper's Figure 1; needs matplotlib).

``--synthetic`` runs the same pipeline on small synthetic KITTI-format data generated into
``<out>/data/synthetic_{raw,odom}`` (or the folders given with ``--kitti_raw`` / ``--kitti_odom``), on the CPU
in minutes: images are PNG, training from scratch (no ImageNet weights) at 96x320 with batch 4 and a constant
learning rate, auto-masking off and Zhou's second-order smoothness at 0.01 (:data:`SYNTHETIC_LOSSES`;
``--paper_losses`` keeps the configs'), depth evaluated against the synthetic Velodyne scans projected with
camera z and plain rounding, pose on the synthetic test sequence. Its numbers show that the pipeline works end
to end; they are not comparable with the paper's.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
import yaml

from plgin_train.config import Config, DataConfig, SyntheticConfig, load_yaml_chain
from plgin_train.constants import METRIC_HEADERS
from plgin_train.device import DEVICE_CHOICES, resolve_device
from plgin_train.errors import USER_ERRORS, add_debug_flag, one_line
from plgin_train.eval.depth import METRIC_NAMES
from plgin_train.eval.pose import evaluate_pose_snippets, load_gt_poses
from plgin_train.experiments.runs import checkpoint_step, md_header, md_row, steps_overrides, train_or_resume
from plgin_train.model import DepthPoseModel
from plgin_train.resources import CONFIGS_DIR  # row names are paths under it without .yaml

#: The paper's Tables 1-3.
PAPER_RESULTS = Path(__file__).with_name("paper_results.yaml")
#: KITTI odometry sequences of Table 2.
KITTI_POSE_SEQUENCES = ("09", "10")
#: Which paper table a row's numbers are taken from, in this order of preference.
DEPTH_TABLES = ("table1", "table3")
#: Training settings of ``--synthetic`` (before the user's overrides).
SYNTHETIC_TRAINING = (
    "data.height=96",
    "data.width=320",
    "train.batch_size=4",
    "train.scheduler_step=0",
    "val.max_batches=2",
)
#: Loss settings of ``--synthetic`` that differ from the paper rows' configs, by loss name (``--paper_losses``
#: keeps the configs'). Both settings fail from scratch on the synthetic data (docs/results.md): auto-masking
#: can lock the low-contrast synthetic road into a wrong depth, and the paper's second-order smoothness 0.5 on
#: the raw disparity collapses DispNet to one input-independent map.
SYNTHETIC_LOSSES = {
    "monodepth2_photometric": {"automask": "false"},
    "second_order_smoothness": {"weight": "0.01"},
}


# ------------------------------------------------------------------------------------------ paper numbers
def load_paper_results(path: str | Path = PAPER_RESULTS) -> dict:
    """The transcribed tables (see the comments at the top of ``paper_results.yaml``)."""
    with open(path) as handle:
        return yaml.safe_load(handle)


def paper_row(paper: dict, row: str, kind: str) -> tuple[str, dict] | None:
    """``(table name, entry)`` of a row in the paper, or None; depth rows prefer Table 1 over Table 3."""
    tables = DEPTH_TABLES if kind == "depth" else ("table2",)
    for table in tables:
        entry = paper.get(table, {}).get("rows", {}).get(row)
        if entry is not None:
            return table, entry
    return None


# ------------------------------------------------------------------------------------------------- rows
def available_rows(configs_dir: str | Path = CONFIGS_DIR) -> list[str]:
    """Every config name under ``configs_dir`` (``ablation/wcl_lambda0.1`` for sub-folders)."""
    root = Path(configs_dir)
    return sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.yaml"))


def config_path(row: str, configs_dir: str | Path = CONFIGS_DIR) -> Path:
    """``<configs_dir>/<row>.yaml``.

    Raises:
        FileNotFoundError: no such config; the message lists the available rows.
    """
    path = Path(configs_dir) / f"{row}.yaml"
    if not path.is_file():
        rows = ", ".join(available_rows(configs_dir))
        raise FileNotFoundError(f"no config for row '{row}' ({path}); available rows: {rows}")
    return path


def row_kind(row: str, configs_dir: str | Path = CONFIGS_DIR) -> str:
    """``depth`` for ``kitti_raw`` configs, ``pose`` for ``kitti_odom`` ones (read without building anything)."""
    dataset = load_yaml_chain(config_path(row, configs_dir)).get("data", {}).get("dataset", DataConfig.dataset)
    if dataset == "kitti_raw":
        return "depth"
    if dataset == "kitti_odom":
        return "pose"
    raise ValueError(f"row '{row}': data.dataset '{dataset}' is neither kitti_raw (depth) nor kitti_odom (pose)")


# ------------------------------------------------------------------------------------------- a reproduction
@dataclass
class Reproduction:
    """What to run and where; see the module docstring.

    Attributes:
        out: output folder (run folders ``<out>/<row>``, ``results.md``, ``results.json``, ``figure1.png``).
        kitti_raw: KITTI raw root for depth rows (``--synthetic``: the synthetic raw folder).
        kitti_odom: KITTI odometry root for pose rows (``--synthetic``: the synthetic odometry folder).
        steps: ``train.max_steps`` of every row; None = the config's full schedule.
        synthetic: synthetic mode (module docstring).
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` for training and evaluation.
        overrides: ``key=value`` config overrides applied after everything else.
        configs_dir: where row configs live.
        eval_batch_size: images per evaluation batch.
        progress: show progress bars.
        synthetic_data: generator settings of ``--synthetic`` (kind is set per dataset).
        paper_losses: ``--synthetic`` keeps the configs' loss settings instead of :data:`SYNTHETIC_LOSSES`.
    """

    out: Path
    kitti_raw: Path | None = None
    kitti_odom: Path | None = None
    steps: int | None = None
    synthetic: bool = False
    device: str = "auto"
    overrides: list[str] = field(default_factory=list)
    configs_dir: Path = CONFIGS_DIR
    eval_batch_size: int = 8
    progress: bool = True
    synthetic_data: SyntheticConfig = field(default_factory=SyntheticConfig)
    paper_losses: bool = False

    def data_root(self, kind: str) -> Path:
        """The dataset of a depth or pose row; raises ValueError naming the missing option."""
        root = self.kitti_raw if kind == "depth" else self.kitti_odom
        if root is None:
            option = "--kitti_raw" if kind == "depth" else "--kitti_odom"
            raise ValueError(f"{kind} rows need {option} (or --synthetic)")
        return Path(root).expanduser()

    def run_dir(self, row: str) -> Path:
        """``<out>/<row>``."""
        return Path(self.out) / row

    def row_overrides(self, row: str, kind: str) -> list[str]:
        """Overrides of a row's config: data, synthetic settings, the user's, then output and length."""
        root = self.data_root(kind)
        # Only the newest checkpoint is evaluated or resumed from (each holds the Adam state: ~320 MB for monodepth2).
        overrides = [f"data.path={root}", f"train.device={self.device}", "output.keep_checkpoints=1"]
        if self.synthetic:
            overrides += [
                f"data.split={root / 'splits'}",
                f"eval.split={root / 'splits'}",
                "data.png=true",
                "data.gt_depth_source=camera_z",
                "data.gt_rounding=round",
                *SYNTHETIC_TRAINING,
            ]
            if not self.paper_losses:
                overrides += synthetic_loss_overrides(config_path(row, self.configs_dir))
            overrides += from_scratch_overrides(config_path(row, self.configs_dir))
        overrides += list(self.overrides)
        overrides.append(f"output.dir={self.run_dir(row)}")
        return overrides + steps_overrides(self.steps)

    def prepare_synthetic(self, kinds: set[str]) -> None:
        """Default the dataset folders to ``<out>/data/synthetic_*`` and generate what is absent."""
        from plgin_train.data.build import ensure_synthetic

        for kind in sorted(kinds):
            name = "raw" if kind == "depth" else "odom"
            attribute = "kitti_raw" if kind == "depth" else "kitti_odom"
            if getattr(self, attribute) is None:
                setattr(self, attribute, Path(self.out) / "data" / f"synthetic_{name}")
            data = DataConfig(path=str(getattr(self, attribute)), synthetic=replace(self.synthetic_data, kind=name))
            ensure_synthetic(data, progress=self.progress)


def synthetic_loss_overrides(config_file: Path) -> list[str]:
    """``losses.<i>.<key>=<value>`` for each loss of the config named in :data:`SYNTHETIC_LOSSES`."""
    losses = load_yaml_chain(config_file).get("losses") or []
    return [
        f"losses.{index}.{key}={value}"
        for index, entry in enumerate(losses)
        for key, value in SYNTHETIC_LOSSES.get(entry.get("name"), {}).items()
    ]


def from_scratch_overrides(config_file: Path) -> list[str]:
    """``model.<net>.pretrained=null`` for each network of the config that names ``pretrained`` (``--synthetic``
    trains from scratch, offline, like the quickstart; an override of the user's comes later and wins)."""
    model = load_yaml_chain(config_file).get("model") or {}
    return [f"model.{net}.pretrained=null" for net in ("depth", "pose") if "pretrained" in (model.get(net) or {})]


def train_row(row: str, kind: str, settings: Reproduction) -> Path:
    """Train a row (or reuse / resume its run folder, :func:`train_or_resume`); returns the newest checkpoint."""
    return train_or_resume(
        row,
        config_path(row, settings.configs_dir),
        settings.row_overrides(row, kind),
        settings.run_dir(row),
        settings.steps,
        settings.progress,
    )


def evaluate_depth_row(
    model: DepthPoseModel, cfg: Config, settings: Reproduction, device: torch.device
) -> dict[str, Any]:
    """Eigen-protocol metrics of a depth row (module docstring), with the constant depth map's on the same
    ground truth as ``constant_baseline`` (:func:`plgin_train.eval.depth.evaluate_model_depth`): the floor a
    trained model must beat, what short synthetic runs should be read against."""
    from plgin_train.eval.depth import evaluate_model_depth
    from plgin_train.eval.gt_export import (
        default_depth_source,
        default_gt_path,
        evaluation_protocol,
        export_gt_depths,
        load_gt_depths,
    )

    root = settings.data_root("depth")
    if settings.synthetic:
        cfg = replace(cfg, data=replace(cfg.data, path=str(root), gt_depth_source="camera_z", gt_rounding="round"))
        return evaluate_model_depth(
            model,
            cfg,
            str(root / "splits"),
            device,
            settings.eval_batch_size,
            progress=settings.progress,
            protocol=evaluation_protocol("camera_z"),
        )
    cfg = replace(cfg, data=replace(cfg.data, path=str(root)))
    split = cfg.eval.split or "eigen"
    depth_source = default_depth_source(split)
    gt_path = default_gt_path(split, depth_source)
    if not gt_path.is_file():
        print(f"exporting the {depth_source} ground truth of split '{split}' to {gt_path}", flush=True)
        export_gt_depths(root, split, gt_path, depth_source, progress=settings.progress)
    return evaluate_model_depth(
        model,
        cfg,
        split,
        device,
        settings.eval_batch_size,
        progress=settings.progress,
        gt_depths=load_gt_depths(gt_path),
        protocol=evaluation_protocol(depth_source),
    )


def pose_sequences(settings: Reproduction) -> list[str]:
    """09 and 10 on KITTI; on synthetic data the sequences that have a ``splits/test_files_NN.txt``."""
    if not settings.synthetic:
        return list(KITTI_POSE_SEQUENCES)
    root = settings.data_root("pose")
    names = sorted(p.stem.rsplit("_", 1)[-1] for p in (root / "splits").glob("test_files_*.txt"))
    if not names:
        raise FileNotFoundError(f"no splits/test_files_NN.txt under {root} (which sequence is the test sequence?)")
    return names


def evaluate_pose_row(
    model: DepthPoseModel, cfg: Config, settings: Reproduction, device: torch.device
) -> dict[str, dict]:
    """Snippet ATE of a pose row on each evaluation sequence: ``{sequence: {ate_mean, ate_std, n_snippets}}``."""
    from plgin_train.eval.predict import model_snippet_poses

    root = settings.data_root("pose")
    results = {}
    for sequence in pose_sequences(settings):
        snippets = model_snippet_poses(
            model, cfg, root, sequence, device, batch_size=settings.eval_batch_size, progress=settings.progress
        )
        results[sequence] = evaluate_pose_snippets(load_gt_poses(root, sequence), snippets)
    return results


def run_row(row: str, settings: Reproduction) -> dict[str, Any]:
    """Train (or reuse) and evaluate one row; returns its entry of ``results.json``."""
    from plgin_train.eval.predict import load_checkpoint_model

    kind = row_kind(row, settings.configs_dir)
    checkpoint = train_row(row, kind, settings)
    device = resolve_device(settings.device, option="--device")
    model, cfg = load_checkpoint_model(checkpoint, device)
    print(f"[{row}] evaluating {checkpoint}", flush=True)
    if kind == "depth":
        metrics: dict = evaluate_depth_row(model, cfg, settings, device)
    else:
        metrics = evaluate_pose_row(model, cfg, settings, device)
    return {
        "row": row,
        "kind": kind,
        "steps": checkpoint_step(checkpoint),
        "resolution": f"{cfg.data.width}x{cfg.data.height}",
        "checkpoint": str(checkpoint),
        "metrics": metrics,
    }


# ------------------------------------------------------------------------------------------------ report
def _wcl_mark(entry: dict | None) -> str:
    if entry is None:
        return ""
    return "yes" if entry.get("wcl") else "no"


def _ate_cell(value: dict | None, mean_key: str, std_key: str) -> str:
    if value is None:
        return "–"
    return f"{value[mean_key]:.4f} ± {value[std_key]:.4f}"


def format_results_markdown(results: Sequence[dict], paper: dict, synthetic: bool) -> str:
    """The markdown report: a depth table and a pose table, each row's numbers next to the paper's.

    The depth table ends with the constant-depth floor of the first depth row that has one (the rows of a run
    share their ground truth).

    Args:
        results: entries of :func:`run_row` (``row``, ``kind``, ``steps``, ``resolution``, ``metrics``).
        paper: :func:`load_paper_results`.
        synthetic: label the numbers as synthetic-data results.
    """
    lines = ["# PLG-IN reproduction", ""]
    if synthetic:
        lines += [
            "**Synthetic data** (`plgin_train.data.synthetic`), small scale on the CPU: these numbers show "
            "the pipeline end to end and are **not comparable** with the paper's KITTI numbers.",
            "",
        ]
    else:
        lines += [
            "KITTI: depth on the Eigen test split against the legacy LiDAR ground truth, pose on odometry "
            "sequences 09 and 10.",
            "",
        ]
    depth = [r for r in results if r["kind"] == "depth"]
    pose = [r for r in results if r["kind"] == "pose"]
    if depth:
        lines += ["## Depth (Eigen protocol, median scaling, depth < 80 m)", ""]
        lines += md_header(
            ["row", "method", "size", "WCL", "source", "steps", *(METRIC_HEADERS[m] for m in METRIC_NAMES)]
        )
        for result in depth:
            found = paper_row(paper, result["row"], "depth")
            entry = found[1] if found else None
            ours = [f"{result['metrics'][m]:.3f}" for m in METRIC_NAMES]
            lines.append(
                md_row(
                    [
                        result["row"],
                        method_label(entry) if entry else "",
                        result["resolution"],
                        _wcl_mark(entry),
                        "ours",
                        str(result["steps"]),
                        *ours,
                    ]
                )
            )
            if found:
                theirs = [f"{found[1]['metrics'][m]:.3f}" for m in METRIC_NAMES]
                source = f"paper ({_table_label(found[0])})"
                lines.append(md_row(["", "", found[1]["resolution"], "", source, "", *theirs]))
        floor = next((r["metrics"]["constant_baseline"] for r in depth if "constant_baseline" in r["metrics"]), None)
        if floor is not None:
            values = [f"{floor[m]:.3f}" for m in METRIC_NAMES]
            lines.append(md_row(["constant depth", "floor: the best constant map", "", "", "ours", "", *values]))
        lines.append("")
    if pose:
        sequences = list(KITTI_POSE_SEQUENCES)
        for result in pose:
            sequences += [s for s in result["metrics"] if s not in sequences]
        lines += ["## Pose (ATE in metres over 5-frame snippets, mean ± std)", ""]
        lines += md_header(["row", "method", "size", "WCL", "source", "steps", *(f"seq {s}" for s in sequences)])
        for result in pose:
            found = paper_row(paper, result["row"], "pose")
            entry = found[1] if found else None
            ours = [_ate_cell(result["metrics"].get(s), "ate_mean", "ate_std") for s in sequences]
            lines.append(
                md_row(
                    [
                        result["row"],
                        entry["method"] if entry else "",
                        result["resolution"],
                        _wcl_mark(entry),
                        "ours",
                        str(result["steps"]),
                        *ours,
                    ]
                )
            )
            if entry:
                theirs = [_ate_cell(entry["ate"].get(s), "mean", "std") for s in sequences]
                lines.append(md_row(["", "", entry["resolution"], "", "paper (Table 2)", "", *theirs]))
        lines.append("")
    return "\n".join(lines)


def _table_label(table: str) -> str:
    return f"Table {table.removeprefix('table')}"


def method_label(entry: dict) -> str:
    """The paper's method name, with lambda_w and the grid for the ablation rows (Table 3)."""
    if entry.get("lambda") is None:
        return entry["method"]
    return f"{entry['method']} (λ {entry['lambda']}, n_c {entry['n_c']}, n_r {entry['n_r']})"


def plot_figure1(results: Sequence[dict], paper: dict, path: str | Path, synthetic: bool = False) -> bool:
    """Sq Rel against RMSE log of the depth rows, ours and the paper's side by side (the paper's Figure 1).

    WCL rows are red, baselines grey; an arrow joins a WCL row to its baseline when both are present.

    Returns:
        False (and writes nothing) when matplotlib is missing or there is no depth row.
    """
    depth = [r for r in results if r["kind"] == "depth"]
    if not depth:
        return False
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return False
    figure = Figure(figsize=(11, 4.5))
    FigureCanvasAgg(figure)
    panels = [("ours, synthetic data" if synthetic else "ours", {r["row"]: r["metrics"] for r in depth})]
    theirs = {}
    for result in depth:
        found = paper_row(paper, result["row"], "depth")
        if found:
            theirs[result["row"]] = found[1]["metrics"]
    panels.append(("paper", theirs))
    for index, (title, points) in enumerate(panels):
        axes = figure.add_subplot(1, 2, index + 1)
        for row, metrics in points.items():
            found = paper_row(paper, row, "depth")
            entry = found[1] if found else {}
            colour = "tab:red" if entry.get("wcl") else "tab:gray"
            point = (metrics["sq_rel"], metrics["rmse_log"])
            axes.scatter(*point, color=colour, s=40, zorder=3)
            axes.annotate(row, point, textcoords="offset points", xytext=(4, 4), fontsize=7)
            baseline = entry.get("baseline")
            if baseline in points:
                start = points[baseline]
                axes.annotate(
                    "",
                    xy=point,
                    xytext=(start["sq_rel"], start["rmse_log"]),
                    arrowprops={"arrowstyle": "->", "color": "tab:red", "alpha": 0.6},
                )
        axes.set_xlabel("Sq Rel (lower is better)")
        axes.set_ylabel("RMSE log (lower is better)")
        axes.set_title(f"{title} (red: + WCL, grey: baseline)")
        axes.grid(alpha=0.3)
        if not points:
            axes.text(0.5, 0.5, "no paper numbers for these rows", ha="center", va="center", transform=axes.transAxes)
    figure.tight_layout()
    figure.savefig(str(path), dpi=120)
    return True


def write_report(results: Sequence[dict], paper: dict, out: str | Path, synthetic: bool) -> list[Path]:
    """Write ``results.md``, ``results.json`` and (with depth rows and matplotlib) ``figure1.png`` into ``out``.

    Returns:
        The written paths.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "results.md", out / "results.json"]
    written[0].write_text(format_results_markdown(results, paper, synthetic))
    written[1].write_text(json.dumps({"synthetic": synthetic, "rows": list(results)}, indent=2) + "\n")
    if any(r["kind"] == "depth" for r in results):
        if plot_figure1(results, paper, out / "figure1.png", synthetic):
            written.append(out / "figure1.png")
        else:
            print("matplotlib is not installed: figure1.png skipped (pip install matplotlib)", flush=True)
    return written


# ------------------------------------------------------------------------------------------ command line
def _parse_size(text: str) -> tuple[int, int]:
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HEIGHTxWIDTH such as 192x640, got {text!r}") from None
    return height, width


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``plgin-train reproduce`` (``scripts/reproduce.py``)."""
    parser = argparse.ArgumentParser(
        description="Train and evaluate rows of the PLG-IN tables and compare them with the paper "
        "(writes results.md, results.json and figure1.png).",
        epilog="Rows are config names under configs/ (e.g. monodepth2_416x128_wcl, zhou_odom, ablation/wcl_lambda0.1). "
        "Trailing key=value pairs override every row's config (e.g. data.png=true train.batch_size=8).",
    )
    parser.add_argument("--rows", help="comma-separated config names")
    parser.add_argument("--list", action="store_true", help="list the rows (configs) and exit")
    parser.add_argument("--kitti_raw", type=Path, help="KITTI raw root (depth rows)")
    parser.add_argument("--kitti_odom", type=Path, help="KITTI odometry root (pose rows)")
    parser.add_argument(
        "--steps", type=int, help="train steps of every row, whatever its train.epochs (default: the config's schedule)"
    )
    parser.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder")
    parser.add_argument("--synthetic", action="store_true", help="small synthetic data on the CPU (not comparable)")
    parser.add_argument("--synthetic_size", type=_parse_size, default=(192, 640), help="rendered HEIGHTxWIDTH")
    parser.add_argument("--synthetic_frames", type=int, default=60, help="frames per synthetic drive / sequence")
    parser.add_argument(
        "--paper_losses",
        action="store_true",
        help="--synthetic: keep the configs' loss settings (default: auto-masking off, "
        "second-order smoothness 0.01; see SYNTHETIC_LOSSES)",
    )
    parser.add_argument("--device", default="auto", help=DEVICE_CHOICES)
    parser.add_argument("--eval_batch_size", type=int, default=8, help="images per evaluation batch")
    parser.add_argument("--no_progress", action="store_true", help="no progress bars")
    add_debug_flag(parser)
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides for every row")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``plgin-train reproduce``; returns the exit status (errors print one line and return 1)."""
    args = build_parser().parse_args(argv)
    if args.list:
        paper = load_paper_results()
        for row in available_rows():
            kind = row_kind(row)
            found = paper_row(paper, row, kind)
            label = "(not in the paper)"
            if found:
                label = f"{method_label(found[1])} {found[1]['resolution']} ({_table_label(found[0])})"
            print(f"{row:32s} {kind:5s} {label}")
        return 0
    if not args.rows:
        print("error: --rows is required (see --list)", file=sys.stderr)
        return 1
    if args.steps is not None and args.steps < 1:
        print(f"error: --steps must be at least 1, got {args.steps}", file=sys.stderr)
        return 1
    rows = [r.strip() for r in args.rows.split(",") if r.strip()]
    height, width = args.synthetic_size
    settings = Reproduction(
        out=args.out,
        kitti_raw=args.kitti_raw,
        kitti_odom=args.kitti_odom,
        steps=args.steps,
        synthetic=args.synthetic,
        device=args.device,
        overrides=list(args.overrides),
        eval_batch_size=args.eval_batch_size,
        progress=not args.no_progress,
        synthetic_data=SyntheticConfig(height=height, width=width, frames=args.synthetic_frames),
        paper_losses=args.paper_losses,
    )
    try:
        kinds = {row: row_kind(row) for row in rows}
        if settings.synthetic:
            settings.prepare_synthetic(set(kinds.values()))
        for kind in set(kinds.values()):
            settings.data_root(kind)
        paper = load_paper_results()
        results = [run_row(row, settings) for row in rows]
    except USER_ERRORS as error:
        if args.debug:
            raise
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 1
    written = write_report(results, paper, settings.out, settings.synthetic)
    print(written[0].read_text())
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
