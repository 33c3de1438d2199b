"""Training throughput: images/s and seconds per optimiser step, and the data loader alone.

    python scripts/bench_train.py [--configs monodepth2_416x128 monodepth2_416x128_wcl
                                   monodepth2_416x128_wcl_converged] [--wcl_backends envelope online]
                                  [--steps 10] [--batch_size 4] [--device cpu] [--amp none] [--threads N]
                                  [--weights runs/<run>/checkpoints/step_<N>.pt]
                                  [--data data/bench_synthetic]

Each config runs on synthetic KITTI-format data (generated on first use at the config's resolution
x 1.5), after ``--warmup`` untimed steps. A config with a WCL entry of the paper's (unrolled) backend gets one
more row per ``--wcl_backends`` entry, with that entry's ``backend`` overridden (``losses.<i>.backend=...``).
"WCL overhead" is a row's extra time per step over the first config's (the baseline without WCL).

``--weights`` starts every config from a trained checkpoint's model weights (e.g. the quickstart's
``runs/quickstart/checkpoints/step_00000300.pt``; same architecture). It matters for WCL: a fresh network
predicts about 0.2 m everywhere, so its clouds fit in a 0.3 m box, where every block of the Sinkhorn cost
matters and the online backend's truncation skips nothing; trained depth maps give metre-scale clouds.
Prints one markdown table.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from plgin_train.checkpoint import CheckpointError, read_checkpoint  # noqa: E402
from plgin_train.config import load_config  # noqa: E402
from plgin_train.data.build import build_dataset, ensure_synthetic  # noqa: E402
from plgin_train.errors import add_debug_flag, one_line_errors  # noqa: E402
from plgin_train.trainer import Trainer, to_device  # noqa: E402
from plgin_train.registry import ConfigError  # noqa: E402


def wcl_index(name: str) -> int | None:
    """Index of the config's WCL loss entry if it uses the paper's unrolled backend, else None."""
    cfg = load_config(REPO / "configs" / f"{name}.yaml")
    for index, entry in enumerate(cfg.losses):
        if entry["name"] == "wcl" and entry.get("backend") in (None, "unrolled") and entry.get("grad") != "envelope":
            return index
    return None


def load_weights(trainer: Trainer, path: Path) -> None:
    """The model weights of a training checkpoint (``checkpoints/step_*.pt``), nothing else."""
    state = read_checkpoint(path, map_location=trainer.device, required=("model",))
    try:
        trainer.model.load_state_dict(state["model"])
    except RuntimeError as error:
        first = str(error).strip().splitlines()[0]
        raise CheckpointError(f"--weights {path} does not fit this config's model: {first}") from None


def bench_config(name: str, args: argparse.Namespace, extra: list[str]) -> dict:
    overrides = [
        f"data.path={args.data}",
        f"data.split={Path(args.data) / 'splits'}",
        "data.png=true",
        "data.synthetic.kind=raw",
        "data.synthetic.height=192",
        "data.synthetic.width=624",
        "data.synthetic.frames=40",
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
        cfg = load_config(REPO / "configs" / f"{name}.yaml", overrides)
    except ConfigError as error:
        raise ConfigError(f"config {name}: {error} (--overrides apply to every config)") from None
    trainer = Trainer(cfg, progress=False)
    if args.weights:
        load_weights(trainer, Path(args.weights))
    loader = DataLoader(trainer.train_set, batch_size=args.batch_size, shuffle=True, drop_last=True)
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
    parser.add_argument("--loader_batches", type=int, default=20)
    parser.add_argument("--weights", default=None,
                        help="start every config from the model weights of this training checkpoint")
    parser.add_argument("--overrides", nargs="*", default=[], help="extra dotted overrides for every config")
    add_debug_flag(parser)
    args = parser.parse_args()
    with one_line_errors(args.debug):
        run(args)


def run(args: argparse.Namespace) -> None:
    """Print the step and data-loader tables."""
    if args.threads is not None:
        torch.set_num_threads(args.threads)

    base = load_config(None, [f"data.path={args.data}", "data.synthetic.kind=raw", "data.synthetic.height=192",
                              "data.synthetic.width=624", "data.synthetic.frames=40"])
    ensure_synthetic(base.data)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {args.device}, "
          f"batch {args.batch_size}, load average {os.getloadavg()[0]:.2f}\n")
    print("| config | resolution | s / step | images / s | WCL overhead |")
    print("|---|---|---|---|---|")
    rows = []
    for name in args.configs:
        rows.append((name, []))
        index = wcl_index(name)
        if index is not None:
            rows += [(f"{name} (backend={b})", [f"losses.{index}.backend={b}"]) for b in args.wcl_backends]
    baseline = 0.0
    for i, (label, extra) in enumerate(rows):
        row = bench_config(label.split(" ")[0], args, extra)
        baseline = row["s_per_step"] if i == 0 else baseline
        overhead = "-" if i == 0 else f"{100 * (row['s_per_step'] / baseline - 1):+.0f} %"
        print(f"| {label} | {row['res']} | {row['s_per_step']:.3f} | {row['img_per_s']:.2f} | {overhead} |",
              flush=True)
    print(f"\nload average {os.getloadavg()[0]:.2f}")
    print("\n| data loader (416x128, train augmentation) | images / s |")
    print("|---|---|")
    for workers in (0, 1, 2):
        print(f"| {workers} workers | {bench_loader(args, workers, 128, 416):.1f} |", flush=True)


if __name__ == "__main__":
    main()
