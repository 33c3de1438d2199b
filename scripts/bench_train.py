"""Training throughput: images/s and seconds per optimiser step, and the data loader alone.

    python scripts/bench_train.py [--configs monodepth2_416x128 monodepth2_416x128_wcl
                                   monodepth2_416x128_wcl_converged] [--wcl_backends envelope online]
                                  [--steps 10] [--batch_size 4] [--device cpu] [--amp none] [--threads N]
                                  [--weights runs/<run>/checkpoints/step_<N>.pt]
                                  [--data data/bench_synthetic] [--synthetic 192x624x40]
                                  [--against REV [--rounds 3]]

Each config runs on synthetic KITTI-format data (generated on first use at the config's resolution
x 1.5), after ``--warmup`` untimed steps. A config with a WCL entry of the paper's (unrolled) backend gets one
more row per ``--wcl_backends`` entry, with that entry's ``backend`` overridden (``losses.<i>.backend=...``).
"WCL overhead" is a row's extra time per step over the first config's (the baseline without WCL).

``--weights`` starts every config from a trained checkpoint's model weights (e.g. the quickstart's
``runs/quickstart/checkpoints/step_00000600.pt``; same architecture). It matters for WCL: a fresh network
predicts about 0.2 m everywhere, so its clouds fit in a 0.3 m box, where every block of the Sinkhorn cost
matters and the online backend's truncation skips nothing; trained depth maps give metre-scale clouds.
Prints one markdown table.

``--against REV`` compares this tree with another revision side by side in one run, since absolute times on a
shared machine drift by 2-4x between sessions: REV is checked out into a temporary git worktree, and every row
is timed ``--rounds`` times in each tree, alternating which tree goes first (ABBA order), each time in a fresh
process that imports that tree's ``plgin_train`` and reads that tree's ``configs/``, on the same batches of the
same synthetic data. The table gives the median seconds per step of each tree and the speed-up (REV / this).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

REPO = Path(__file__).resolve().parents[1]
# The tree whose plgin_train and configs/ are measured: this repository, or (internal ``--tree DIR``, the worker
# processes of ``--against``) another checkout. It has to be on sys.path before the imports below.
WORKER = "--tree" in sys.argv[:-1]
TREE = Path(sys.argv[sys.argv.index("--tree") + 1]).resolve() if WORKER else REPO
sys.path.insert(0, str(TREE))
RESULT_TAG = "BENCH_RESULT "

# Only names that every tree compared with --against has; newer modules are imported where they are used.
from plgin_train.config import load_config  # noqa: E402
from plgin_train.data.build import build_dataset, ensure_synthetic  # noqa: E402
from plgin_train.trainer import Trainer, to_device  # noqa: E402
from plgin_train.registry import ConfigError  # noqa: E402


def wcl_index(name: str) -> int | None:
    """Index of the config's WCL loss entry if it uses the paper's unrolled backend, else None."""
    cfg = load_config(TREE / "configs" / f"{name}.yaml")
    for index, entry in enumerate(cfg.losses):
        if entry["name"] == "wcl" and entry.get("backend") in (None, "unrolled") and entry.get("grad") != "envelope":
            return index
    return None


def load_weights(trainer: Trainer, path: Path) -> None:
    """The model weights of a training checkpoint (``checkpoints/step_*.pt``), nothing else."""
    from plgin_train.checkpoint import CheckpointError, read_checkpoint

    state = read_checkpoint(path, map_location=trainer.device, required=("model",))
    try:
        trainer.model.load_state_dict(state["model"])
    except RuntimeError as error:
        first = str(error).strip().splitlines()[0]
        raise CheckpointError(f"--weights {path} does not fit this config's model: {first}") from None


def synthetic_overrides(args: argparse.Namespace) -> list[str]:
    """The size of the generated synthetic data, ``--synthetic HxWxFRAMES``."""
    try:
        height, width, frames = (int(v) for v in args.synthetic.split("x"))
    except ValueError:
        raise SystemExit(f"bench_train: --synthetic {args.synthetic!r}: expected HEIGHTxWIDTHxFRAMES, e.g. 192x624x40")
    return [f"data.synthetic.height={height}", f"data.synthetic.width={width}", f"data.synthetic.frames={frames}"]


def bench_config(name: str, args: argparse.Namespace, extra: list[str]) -> dict:
    overrides = [
        f"data.path={args.data}",
        f"data.split={Path(args.data) / 'splits'}",
        "data.png=true",
        "data.synthetic.kind=raw",
        *synthetic_overrides(args),
        f"train.batch_size={args.batch_size}",
        f"train.device={args.device}",
        f"train.amp={args.amp}",
        "train.num_workers=0",
        "output.tensorboard=false",
        "output.dir=/tmp/plgin_bench_run",
        *args.overrides,
        *extra,
    ]
    try:
        cfg = load_config(TREE / "configs" / f"{name}.yaml", overrides)
    except ConfigError as error:
        raise ConfigError(f"config {name}: {error} (--overrides apply to every config)") from None
    trainer = Trainer(cfg, progress=False)
    if args.weights:
        load_weights(trainer, Path(args.weights))
    # The same batches in every process and tree: the shuffle has its own seeded generator.
    loader = DataLoader(trainer.train_set, batch_size=args.batch_size, shuffle=True, drop_last=True,
                        generator=torch.Generator().manual_seed(0))
    batches = [to_device(b, trainer.device) for _, b in zip(range(args.steps + args.warmup), loader)]
    for batch in batches[: args.warmup]:
        trainer.train_step(batch)
    if trainer.device.type == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    for batch in batches[args.warmup :]:
        trainer.train_step(batch)
    if trainer.device.type == "cuda":
        torch.cuda.synchronize()
    seconds = (time.perf_counter() - start) / len(batches[args.warmup :])
    return {"config": name, "res": f"{cfg.data.width}x{cfg.data.height}", "s_per_step": seconds,
            "img_per_s": args.batch_size / seconds}


def bench_loader(args: argparse.Namespace, workers: int, height: int, width: int) -> float:
    cfg = load_config(None, [
        f"data.path={args.data}", f"data.split={Path(args.data) / 'splits'}", "data.png=true",
        f"data.height={height}", f"data.width={width}",
    ])
    dataset = build_dataset(cfg.data, "train", is_train=True)
    loader = DataLoader(dataset, batch_size=args.batch_size, shuffle=True, num_workers=workers, drop_last=True)
    iterator = iter(loader)
    next(iterator)  # start-up of the workers is not throughput
    start, images = time.perf_counter(), 0
    for _, batch in zip(range(args.loader_batches), iterator):
        images += batch[("color", 0, 0)].shape[0]
    return images / (time.perf_counter() - start)


def table_rows(args: argparse.Namespace) -> list[tuple[str, list[str]]]:
    """(label, extra overrides) per table row: each config, plus one row per ``--wcl_backends`` entry for the
    configs whose WCL uses the paper's unrolled backend."""
    rows = []
    for name in args.configs:
        rows.append((name, []))
        index = wcl_index(name)
        if index is not None:
            rows += [(f"{name} (backend={b})", [f"losses.{index}.backend={b}"]) for b in args.wcl_backends]
    return rows


def worker_command(args: argparse.Namespace, tree: Path, label: str, extra: list[str]) -> list[str]:
    """The command that times one row in a fresh process importing ``tree``'s plgin_train."""
    command = [sys.executable, str(Path(__file__).resolve()), "--tree", str(tree), "--row", label,
               "--steps", str(args.steps), "--warmup", str(args.warmup), "--batch_size", str(args.batch_size),
               "--device", args.device, "--amp", args.amp, "--data", args.data, "--synthetic", args.synthetic]
    if args.threads is not None:
        command += ["--threads", str(args.threads)]
    if args.weights:
        command += ["--weights", args.weights]
    return command + ["--overrides", *args.overrides, *extra]


def run_worker(command: list[str], tree: Path) -> float:
    """Seconds per step reported by one worker process; a failed worker stops the comparison."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=tree)
    results = [line for line in done.stdout.splitlines() if line.startswith(RESULT_TAG)]
    if done.returncode != 0 or not results:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"bench_train: the run in {tree} failed (exit {done.returncode}): {last}")
    return json.loads(results[-1][len(RESULT_TAG):])["s_per_step"]


def check_revision(rev: str) -> None:
    """Stop with one line unless ``rev`` names a commit of this repository."""
    done = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"bench_train: --against {rev}: cannot check it out: not a commit of {REPO}")


def checkout(rev: str, into: Path) -> Path:
    """A detached git worktree of ``rev`` of this repository under ``into``."""
    tree = into / "against"
    done = subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), rev],
                          capture_output=True, text=True)
    if done.returncode != 0:
        message = (done.stderr.strip().splitlines() or ["git failed"])[-1]
        raise SystemExit(f"bench_train: --against {rev}: cannot check it out: {message}")
    return tree


def compare_trees(args: argparse.Namespace) -> None:
    """Time every row in this tree and in ``--against``'s, alternately, and print the ratio."""
    with tempfile.TemporaryDirectory(prefix="bench_against_") as tmp:
        other = checkout(args.against, Path(tmp))
        try:
            rev = subprocess.run(["git", "-C", str(other), "rev-parse", "--short", "HEAD"], capture_output=True,
                                 text=True).stdout.strip()
            print(f"this tree {REPO} against {args.against} ({rev}); {args.rounds} rounds per tree, alternating; "
                  f"torch {torch.__version__}, {args.threads or torch.get_num_threads()} threads, device "
                  f"{args.device}, batch {args.batch_size}, load average {os.getloadavg()[0]:.2f}\n")
            print(f"| config | this tree s / step | {args.against} s / step | speed-up ({args.against} / this) "
                  "| rounds (this; against) |")
            print("|---|---|---|---|---|")
            for label, extra in table_rows(args):
                times: dict[Path, list[float]] = {REPO: [], other: []}
                for round_ in range(args.rounds):
                    for tree in ((REPO, other) if round_ % 2 == 0 else (other, REPO)):
                        times[tree].append(run_worker(worker_command(args, tree, label, extra), tree))
                mine, theirs = statistics.median(times[REPO]), statistics.median(times[other])
                detail = "; ".join(", ".join(f"{t:.3f}" for t in times[tree]) for tree in (REPO, other))
                print(f"| {label} | {mine:.3f} | {theirs:.3f} | {theirs / mine:.2f}x | {detail} |", flush=True)
            print(f"\nload average {os.getloadavg()[0]:.2f}")
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(other)],
                           capture_output=True)
            shutil.rmtree(other, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configs", nargs="+",
                        default=["monodepth2_416x128", "monodepth2_416x128_wcl", "monodepth2_416x128_wcl_converged"])
    parser.add_argument("--wcl_backends", nargs="*", default=["envelope", "online"],
                        help="extra rows for the unrolled WCL configs with losses.<i>.backend overridden")
    parser.add_argument("--threads", type=int, default=None, help="intra-op threads (default: torch's)")
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--batch_size", type=int, default=4)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--amp", default="none")
    parser.add_argument("--data", default=str(REPO / "data" / "bench_synthetic"))
    parser.add_argument("--synthetic", default="192x624x40",
                        help="HEIGHTxWIDTHxFRAMES of the synthetic data generated into --data on first use")
    parser.add_argument("--loader_batches", type=int, default=20)
    parser.add_argument("--weights", default=None,
                        help="start every config from the model weights of this training checkpoint")
    parser.add_argument("--overrides", nargs="*", default=[], help="extra dotted overrides for every config")
    parser.add_argument("--against", default=None, metavar="REV",
                        help="time this tree and git revision REV alternately in one run and print the ratio")
    parser.add_argument("--rounds", type=int, default=3, help="with --against: timings per tree and row")
    parser.add_argument("--no_loader", action="store_true", help="skip the data loader table")
    parser.add_argument("--tree", default=None, help=argparse.SUPPRESS)  # worker of --against: measure this tree
    parser.add_argument("--row", default=None, help=argparse.SUPPRESS)  # worker: the row label to time
    if WORKER:  # the other tree may predate plgin_train.errors: a failing worker's last line is reported
        run(parser.parse_args())
        return
    from plgin_train.errors import add_debug_flag, one_line_errors

    add_debug_flag(parser)
    args = parser.parse_args()
    with one_line_errors(args.debug):
        run(args)


def run(args: argparse.Namespace) -> None:
    """Print the step and data-loader tables, or (a worker of ``--against``) one row's JSON line."""
    if args.steps < 1 or args.warmup < 0 or args.rounds < 1:
        raise SystemExit("bench_train: --steps and --rounds must be >= 1 and --warmup >= 0")
    if args.threads is not None:
        torch.set_num_threads(args.threads)

    if args.row is not None:  # a worker: one row, one JSON line
        row = bench_config(args.row.split(" ")[0], args, [])
        print(RESULT_TAG + json.dumps(row), flush=True)
        return

    if args.against is not None:
        check_revision(args.against)
    base = load_config(None, [f"data.path={args.data}", "data.synthetic.kind=raw", *synthetic_overrides(args)])
    ensure_synthetic(base.data)
    if args.against is not None:
        compare_trees(args)
        return
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {args.device}, "
          f"batch {args.batch_size}, load average {os.getloadavg()[0]:.2f}\n")
    print("| config | resolution | s / step | images / s | WCL overhead |")
    print("|---|---|---|---|---|")
    baseline = 0.0
    for i, (label, extra) in enumerate(table_rows(args)):
        row = bench_config(label.split(" ")[0], args, extra)
        baseline = row["s_per_step"] if i == 0 else baseline
        overhead = "-" if i == 0 else f"{100 * (row['s_per_step'] / baseline - 1):+.0f} %"
        print(f"| {label} | {row['res']} | {row['s_per_step']:.3f} | {row['img_per_s']:.2f} | {overhead} |",
              flush=True)
    print(f"\nload average {os.getloadavg()[0]:.2f}")
    if args.no_loader:
        return
    print("\n| data loader (416x128, train augmentation) | images / s |")
    print("|---|---|")
    for workers in (0, 1, 2):
        print(f"| {workers} workers | {bench_loader(args, workers, 128, 416):.1f} |", flush=True)


if __name__ == "__main__":
    main()
