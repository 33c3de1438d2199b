"""Training throughput: images/s and seconds per optimiser step, and the data loader alone.

    python scripts/bench_train.py [--configs monodepth2_416x128 monodepth2_416x128_wcl
                                   monodepth2_416x128_wcl_converged] [--wcl_backends envelope online]
                                  [--steps 10] [--batch_size 4] [--device cpu] [--amp none] [--threads N]
                                  [--weights runs/<run>/checkpoints/step_<N>.pt]
                                  [--data data/bench_synthetic] [--synthetic 192x624x40]
                                  [--against REV [--rounds 3]] [--loader_only] [--no_loader]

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

The loader table (``--no_loader`` skips it, ``--loader_only`` prints only it) measures the input pipeline at
``--loader_size`` (640x192) on full-size synthetic KITTI (1242x375, made into ``--loader_data`` on first use with
its JPEG copies and the prepared cache of that size): per image source, a worker's milliseconds per training
item (3 frames, 4 scales, flip and colour jitter as the trainer sets them up, timed in one process on one
thread, as a DataLoader worker runs), the items/s of ``--loader_workers`` worker processes, and the cost per item
of what this tree runs on ``--device`` after the transfer (the coarser pyramid scales, the colour jitter);
next to it the images/s that the first config's step consumes. With ``--against`` both trees' loader rows are
measured alternately (``--rounds``) in fresh processes, and the ratio of the worker costs is printed.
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
from plgin_train.registry import ConfigError  # noqa: E402
from plgin_train.trainer import Trainer, to_device  # noqa: E402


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
        raise SystemExit(
            f"bench_train: --synthetic {args.synthetic!r}: expected HEIGHTxWIDTHxFRAMES, e.g. 192x624x40"
        ) from None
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
    loader = DataLoader(
        trainer.train_set,
        batch_size=args.batch_size,
        shuffle=True,
        drop_last=True,
        generator=torch.Generator().manual_seed(0),
    )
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
    mode = "eager"
    if cfg.train.compile:
        # train.compile falls back to eager where compilation fails: say which one was timed.
        from torch._dynamo.utils import counters

        graphs = counters["stats"]["unique_graphs"]
        mode = f"compiled ({graphs} graphs)" if graphs else "eager (torch.compile fell back)"
    return {
        "config": name,
        "res": f"{cfg.data.width}x{cfg.data.height}",
        "s_per_step": seconds,
        "img_per_s": args.batch_size / seconds,
        "mode": mode,
        "amp": cfg.train.amp,
    }


#: Image sources of the loader table: label -> overrides (full-size JPEGs, or the prepared cache of the size).
LOADER_SOURCES = {
    "JPEG (full size)": ["data.png=false", "data.use_resized=false"],
    "prepared cache": ["data.use_resized=true"],
}


def loader_dataset(args: argparse.Namespace, source: str):
    """The training set of ``args.loader_data`` at ``--loader_size`` from ``source``, as the trainer sets it up
    (seeded per-sample augmentation; the jitter deferred to the device where this tree does that)."""
    from plgin_train.trainer import SeededAugmentation

    width, height = (int(v) for v in args.loader_size.split("x"))
    cfg = load_config(
        None,
        [
            f"data.path={args.loader_data}",
            f"data.split={Path(args.loader_data) / 'splits'}",
            f"data.height={height}",
            f"data.width={width}",
            *LOADER_SOURCES[source],
        ],
    )
    dataset = build_dataset(cfg.data, "train", is_train=True)
    # as the trainer does, where this tree can: the jitter and the coarser scales on the device
    deferred = hasattr(dataset, "defer_pyramid")
    if deferred:
        dataset.defer_pyramid = True
        dataset.defer_color_jitter = dataset.can_defer_color_jitter
    return SeededAugmentation(dataset, 0), cfg, deferred


def bench_loader_row(args: argparse.Namespace, source: str) -> dict:
    """One tree's loader numbers for ``source``: a worker's ms per item (in this process, one thread, as a
    DataLoader worker runs), items/s of each ``--loader_workers`` count, and (where this tree defers them) the
    ms per item of the pyramid and the jitter on ``--device`` after the transfer."""
    dataset, cfg, deferred = loader_dataset(args, source)
    keys = [(0, i % len(dataset)) for i in range(args.loader_items + 2)]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    for key in keys[:2]:
        dataset[key]
    start = time.perf_counter()
    items = [dataset[key] for key in keys[2:]]
    ms_item = 1000 * (time.perf_counter() - start) / len(items)
    torch.set_num_threads(threads)
    rates = {}
    for workers in args.loader_workers:
        count = max(workers, 1) * args.loader_batches * args.batch_size
        sampler = [(0, i % len(dataset)) for i in range(count + max(workers, 1) * args.batch_size)]
        loader = DataLoader(
            dataset,
            batch_size=args.batch_size,
            sampler=sampler,
            num_workers=workers,
            drop_last=True,
            prefetch_factor=2 if workers else None,
        )
        iterator = iter(loader)
        for _ in range(max(workers, 1)):
            next(iterator)  # the workers' start-up and first batch are not throughput
        start, seen = time.perf_counter(), 0
        for batch in iterator:
            seen += batch[("color", 0, 0)].shape[0]
        rates[str(workers)] = seen / (time.perf_counter() - start)
    jitter_ms = None
    if deferred:
        from plgin_train.trainer import add_color_aug, add_pyramid

        def device_work(batch: dict) -> None:
            add_color_aug(add_pyramid(dict(batch), cfg.data.frame_ids, dataset.dataset.scales), cfg.data.frame_ids)

        device = torch.device(
            args.device if args.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu")
        )
        batch = to_device(torch.utils.data.default_collate(items[: args.batch_size]), device)
        device_work(batch)  # warm-up
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        for _ in range(5):
            device_work(batch)
        if device.type == "cuda":
            torch.cuda.synchronize()
        jitter_ms = 1000 * (time.perf_counter() - start) / (5 * args.batch_size)
    return {"source": source, "ms_item": ms_item, "rates": rates, "jitter_ms": jitter_ms}


def prepare_loader_data(args: argparse.Namespace) -> None:
    """Synthetic KITTI at ``--loader_synthetic`` (default KITTI's full size, 1242x375, PNG), its JPEG copies and
    the cache at ``--loader_size``, made once into ``--loader_data`` (``plgin_train.data.prepare``)."""
    root = Path(args.loader_data)
    try:
        height, width, frames = (int(v) for v in args.loader_synthetic.split("x"))
    except ValueError:
        raise SystemExit(
            f"bench_train: --loader_synthetic {args.loader_synthetic!r}: expected HEIGHTxWIDTHxFRAMES"
        ) from None
    if not (root / "splits").is_dir():
        from plgin_train.data.synthetic import generate_raw

        print(f"generating synthetic KITTI-format raw data into {root} ...", flush=True)
        # every core renders (the generator's default is 2 processes)
        generate_raw(root, height=height, width=width, n_frames=frames, workers=os.cpu_count() or 2, progress=False)
    for extra in (["--jpeg"], ["--resize", args.loader_size]):
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "plgin_train.data.prepare",
                "--data_path",
                str(root),
                "--no-progress",
                "--jobs",
                str(os.cpu_count() or 2),
                *extra,
            ],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONPATH": str(REPO)},
        )
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise SystemExit(f"bench_train: preparing {root} ({' '.join(extra)}) failed: {last}")


def loader_table(rows: dict[str, list[dict]], args: argparse.Namespace, step_rate: float | None) -> None:
    """The loader table: per source and tree, a worker's ms per item, items/s of N workers, the device jitter."""
    workers = args.loader_workers
    consumed = f"{step_rate:.1f}" if step_rate is not None else "not measured"
    print(
        f"\nData loader at {args.loader_size}, train augmentation (3 frames, 4 scales, flip, jitter); batch "
        f"{args.batch_size}; the step consumes {consumed} images/s (first config row)\n"
    )
    header = " | ".join(f"{n} workers items / s" for n in workers)
    print(f"| source | tree | worker ms / item | {header} | device ms / item (pyramid, jitter) |")
    print("|---|---|---|" + "---|" * len(workers) + "---|")
    for tree, results in rows.items():
        for r in results:
            jitter = f"{r['jitter_ms']:.2f}" if r["jitter_ms"] is not None else "- (all in the worker)"
            rates = " | ".join(f"{r['rates'][str(n)]:.1f}" for n in workers)
            print(f"| {r['source']} | {tree} | {r['ms_item']:.1f} | {rates} | {jitter} |", flush=True)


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
    command = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--tree",
        str(tree),
        "--row",
        label,
        "--steps",
        str(args.steps),
        "--warmup",
        str(args.warmup),
        "--batch_size",
        str(args.batch_size),
        "--device",
        args.device,
        "--amp",
        args.amp,
        "--data",
        args.data,
        "--synthetic",
        args.synthetic,
    ]
    if args.threads is not None:
        command += ["--threads", str(args.threads)]
    if args.weights:
        command += ["--weights", args.weights]
    return command + ["--overrides", *args.overrides, *extra]


def run_worker(command: list[str], tree: Path) -> float:
    """Seconds per step reported by one worker process; a failed worker stops the comparison."""
    return run_worker_json(command, tree, "run")["s_per_step"]


def check_revision(rev: str) -> None:
    """Stop with one line unless ``rev`` names a commit of this repository."""
    done = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise SystemExit(f"bench_train: --against {rev}: cannot check it out: not a commit of {REPO}")


def checkout(rev: str, into: Path) -> Path:
    """A detached git worktree of ``rev`` of this repository under ``into``."""
    tree = into / "against"
    done = subprocess.run(
        ["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), rev], capture_output=True, text=True
    )
    if done.returncode != 0:
        message = (done.stderr.strip().splitlines() or ["git failed"])[-1]
        raise SystemExit(f"bench_train: --against {rev}: cannot check it out: {message}")
    return tree


def compare_trees(args: argparse.Namespace) -> None:
    """Time every row in this tree and in ``--against``'s, alternately, and print the ratio."""
    with tempfile.TemporaryDirectory(prefix="bench_against_") as tmp:
        other = checkout(args.against, Path(tmp))
        try:
            rev = subprocess.run(
                ["git", "-C", str(other), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
            ).stdout.strip()
            print(
                f"this tree {REPO} against {args.against} ({rev}); {args.rounds} rounds per tree, alternating; "
                f"torch {torch.__version__}, {args.threads or torch.get_num_threads()} threads, device "
                f"{args.device}, batch {args.batch_size}, load average {os.getloadavg()[0]:.2f}\n"
            )
            print(
                f"| config | this tree s / step | {args.against} s / step | speed-up ({args.against} / this) "
                "| rounds (this; against) |"
            )
            print("|---|---|---|---|---|")
            for label, extra in table_rows(args):
                times: dict[Path, list[float]] = {REPO: [], other: []}
                for round_ in range(args.rounds):
                    for tree in (REPO, other) if round_ % 2 == 0 else (other, REPO):
                        times[tree].append(run_worker(worker_command(args, tree, label, extra), tree))
                mine, theirs = statistics.median(times[REPO]), statistics.median(times[other])
                detail = "; ".join(", ".join(f"{t:.3f}" for t in times[tree]) for tree in (REPO, other))
                print(f"| {label} | {mine:.3f} | {theirs:.3f} | {theirs / mine:.2f}x | {detail} |", flush=True)
            print(f"\nload average {os.getloadavg()[0]:.2f}")
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(other)], capture_output=True)
            shutil.rmtree(other, ignore_errors=True)


def compare_loaders(args: argparse.Namespace) -> None:
    """The loader table of this tree and ``--against``'s, each source timed ``--rounds`` times per tree in
    fresh processes, alternating which tree goes first; the median round (by ms / item) of each is shown,
    then the ratio of the worker costs."""
    prepare_loader_data(args)
    with tempfile.TemporaryDirectory(prefix="bench_against_") as tmp:
        other = checkout(args.against, Path(tmp))
        try:
            rows: dict[str, list[dict]] = {"this": [], args.against: []}
            for source in LOADER_SOURCES:
                runs: dict[Path, list[dict]] = {REPO: [], other: []}
                for round_ in range(args.rounds):
                    for tree in (REPO, other) if round_ % 2 == 0 else (other, REPO):
                        command = [
                            sys.executable,
                            str(Path(__file__).resolve()),
                            "--tree",
                            str(tree),
                            "--loader_row",
                            source,
                            "--loader_data",
                            args.loader_data,
                            "--loader_size",
                            args.loader_size,
                            "--loader_synthetic",
                            args.loader_synthetic,
                            "--loader_items",
                            str(args.loader_items),
                            "--loader_batches",
                            str(args.loader_batches),
                            "--batch_size",
                            str(args.batch_size),
                            "--device",
                            args.device,
                            "--loader_workers",
                            *map(str, args.loader_workers),
                        ]
                        runs[tree].append(run_worker_json(command, tree))
                for tree, label in ((REPO, "this"), (other, args.against)):
                    ordered = sorted(runs[tree], key=lambda r: r["ms_item"])
                    rows[label].append(ordered[len(ordered) // 2])
            loader_table(rows, args, None)
            print("\n| source | worker ms / item, this | " + args.against + " | reduction |\n|---|---|---|---|")
            for mine, theirs in zip(rows["this"], rows[args.against]):
                print(
                    f"| {mine['source']} | {mine['ms_item']:.1f} | {theirs['ms_item']:.1f} | "
                    f"{theirs['ms_item'] / mine['ms_item']:.2f}x |"
                )
            print(f"\nload average {os.getloadavg()[0]:.2f}")
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(other)], capture_output=True)
            shutil.rmtree(other, ignore_errors=True)


def run_worker_json(command: list[str], tree: Path, what: str = "loader run") -> dict:
    """The JSON result of one worker process (this script's copy in REPO, importing ``tree``); a failed worker
    stops the comparison, naming ``what`` it was."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=tree)
    results = [line for line in done.stdout.splitlines() if line.startswith(RESULT_TAG)]
    if done.returncode != 0 or not results:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"bench_train: the {what} in {tree} failed (exit {done.returncode}): {last}")
    return json.loads(results[-1][len(RESULT_TAG) :])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--configs",
        nargs="+",
        default=["monodepth2_416x128", "monodepth2_416x128_wcl", "monodepth2_416x128_wcl_converged"],
    )
    parser.add_argument(
        "--wcl_backends",
        nargs="*",
        default=["envelope", "online"],
        help="extra rows for the unrolled WCL configs with losses.<i>.backend overridden",
    )
    parser.add_argument("--threads", type=int, default=None, help="intra-op threads (default: torch's)")
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--batch_size", type=int, default=4)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--amp", default="none")
    parser.add_argument("--data", default=str(REPO / "data" / "bench_synthetic"))
    parser.add_argument(
        "--synthetic",
        default="192x624x40",
        help="HEIGHTxWIDTHxFRAMES of the synthetic data generated into --data on first use",
    )
    parser.add_argument("--loader_batches", type=int, default=20)
    parser.add_argument(
        "--weights", default=None, help="start every config from the model weights of this training checkpoint"
    )
    parser.add_argument("--overrides", nargs="*", default=[], help="extra dotted overrides for every config")
    parser.add_argument(
        "--against",
        default=None,
        metavar="REV",
        help="time this tree and git revision REV alternately in one run and print the ratio",
    )
    parser.add_argument("--rounds", type=int, default=3, help="with --against: timings per tree and row")
    parser.add_argument("--no_loader", action="store_true", help="skip the data loader table")
    parser.add_argument("--tree", default=None, help=argparse.SUPPRESS)  # worker of --against: measure this tree
    parser.add_argument("--row", default=None, help=argparse.SUPPRESS)  # worker: the row label to time
    parser.add_argument("--loader_row", default=None, help=argparse.SUPPRESS)  # worker: a loader source to time
    parser.add_argument(
        "--loader_data",
        default=str(REPO / "data" / "bench_loader"),
        help="full-size synthetic KITTI for the loader table (made on first use: 1242x375 PNG, "
        "JPEG copies, the --loader_size cache)",
    )
    parser.add_argument("--loader_size", default="640x192", help="WxH of the loader table's items")
    parser.add_argument(
        "--loader_synthetic",
        default="375x1242x16",
        help="HEIGHTxWIDTHxFRAMES of the full-size synthetic data made into --loader_data",
    )
    parser.add_argument("--loader_items", type=int, default=20, help="items a worker's ms / item is timed on")
    parser.add_argument(
        "--loader_workers",
        type=int,
        nargs="+",
        default=[2, 8],
        help="worker counts of the loader table's items / s columns",
    )
    parser.add_argument("--loader_only", action="store_true", help="only the loader table (no training steps)")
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

    if args.loader_row is not None:  # a worker of --against: one tree's loader numbers, one JSON line
        print(RESULT_TAG + json.dumps(bench_loader_row(args, args.loader_row)), flush=True)
        return

    if args.row is not None:  # a worker: one row, one JSON line
        row = bench_config(args.row.split(" ")[0], args, [])
        print(RESULT_TAG + json.dumps(row), flush=True)
        return

    if args.against is not None:
        check_revision(args.against)
    if not args.loader_only:
        base = load_config(None, [f"data.path={args.data}", "data.synthetic.kind=raw", *synthetic_overrides(args)])
        ensure_synthetic(base.data)
    if args.against is not None:
        if not args.loader_only:
            compare_trees(args)
        if not args.no_loader:
            compare_loaders(args)
        return
    if args.loader_only:
        prepare_loader_data(args)
        loader_table({"this": [bench_loader_row(args, source) for source in LOADER_SOURCES]}, args, None)
        return
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {args.device}, "
        f"batch {args.batch_size}, load average {os.getloadavg()[0]:.2f}\n"
    )
    print("| config | resolution | mode | s / step | images / s | WCL overhead |")
    print("|---|---|---|---|---|---|")
    baseline, first_rate = 0.0, None
    for i, (label, extra) in enumerate(table_rows(args)):
        row = bench_config(label.split(" ")[0], args, extra)
        baseline = row["s_per_step"] if i == 0 else baseline
        overhead = "-" if i == 0 else f"{100 * (row['s_per_step'] / baseline - 1):+.0f} %"
        print(
            f"| {label} | {row['res']} | {row['mode']}, amp {row['amp']} | {row['s_per_step']:.3f} | "
            f"{row['img_per_s']:.2f} | {overhead} |",
            flush=True,
        )
        first_rate = row["img_per_s"] if i == 0 else first_rate
    print(f"\nload average {os.getloadavg()[0]:.2f}")
    if args.no_loader:
        return
    prepare_loader_data(args)
    loader_table({"this": [bench_loader_row(args, source) for source in LOADER_SOURCES]}, args, first_rate)


if __name__ == "__main__":
    main()
