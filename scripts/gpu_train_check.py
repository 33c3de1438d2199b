"""Real ``Trainer.train`` runs, measured: images/s, GPU utilisation, host syncs per step, peak GPU memory.

    python scripts/gpu_train_check.py [--configs monodepth2 monodepth2_wcl] [--amp none bf16] [--steps 200]
                                      [--batch_size 12] [--workers 8] [--size 640x192] [--device cuda]
                                      [--data data/gpu_check_kitti] [--synthetic 375x1242x40] [--dry]

Each (config, precision) pair trains ``--steps`` steps with the real loop: DataLoader workers reading the prepared
cache of ``--size`` (synthetic KITTI raw at ``--synthetic`` made into ``--data`` on first use, then
``plgin_train.data.prepare --resize``), validation and a checkpoint at the last step. The training step is wrapped
to measure, from step ``--skip`` on (cuDNN autotuning and allocator warm-up excluded):

* images/s: the batch over the median interval between two steps' starts (epoch ends, with a checkpoint each on a
  small synthetic split, left out), and the mean over the wall time of the measured steps;
* GPU utilisation: the summed CUDA-event time of the steps over that wall time (below 100 % the GPU waited for
  the host: input pipeline, Python, host syncs);
* host syncs per step: the synchronising CUDA operations counted by ``torch.cuda.set_sync_debug_mode("warn")``
  (median and maximum over the measured steps; logging steps read their values, one more each);
* peak GPU memory (``torch.cuda.max_memory_allocated``) and the whole run's wall time (with set-up, validation and
  the checkpoint).

``--dry`` runs the same code on the CPU at a tiny size (the test suite does, so the script cannot rot before its
first GPU run); GPU columns then read "n/a".
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from plgin_train.checkpoint import newest_checkpoint  # noqa: E402
from plgin_train.config import load_config  # noqa: E402
from plgin_train.trainer import Trainer  # noqa: E402


def prepare_data(args: argparse.Namespace) -> None:
    """Synthetic KITTI raw at ``--synthetic`` and its prepared cache at ``--size`` (made once)."""
    height, width, frames = (int(v) for v in args.synthetic.split("x"))
    root = Path(args.data)
    if not (root / "splits").is_dir():
        from plgin_train.data.synthetic import generate_raw

        # every core renders (the generator's default is 2 processes)
        generate_raw(root, height=height, width=width, n_frames=frames, workers=os.cpu_count() or 2, progress=False)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "plgin_train.data.prepare",
            "--data_path",
            args.data,
            "--resize",
            args.size,
            "--jobs",
            str(max(1, args.workers)),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    if done.returncode != 0:
        raise SystemExit(
            f"gpu_train_check: prepare --resize {args.size} failed: "
            f"{(done.stderr.strip().splitlines() or ['no output'])[-1]}"
        )


def measure(config: str, amp: str, args: argparse.Namespace, out: Path) -> dict:
    width, height = (int(v) for v in args.size.split("x"))
    overrides = [
        f"data.path={args.data}",
        f"data.split={Path(args.data) / 'splits'}",
        f"data.height={height}",
        f"data.width={width}",
        f"train.batch_size={args.batch_size}",
        f"train.num_workers={args.workers}",
        f"train.max_steps={args.steps}",
        f"train.device={args.device}",
        f"train.amp={amp}",
        f"val.every={args.steps}",
        f"val.max_batches={args.val_batches}",
        f"output.checkpoint_every={args.steps}",
        "output.tensorboard=false",
        "output.image_every=0",
        f"output.log_every={args.log_every}",
        "eval.after_training=false",
        f"output.dir={out}",
        *args.overrides,
    ]
    cfg = load_config(REPO / "configs" / f"{config}.yaml", overrides)
    run_start = time.perf_counter()
    trainer = Trainer(cfg, progress=False)
    cuda = trainer.device.type == "cuda"
    step = trainer.train_step
    records: list[tuple[float, float, object, object, int]] = []

    def timed(batch: dict):
        start_event = end_event = None
        if cuda:
            start_event, end_event = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            start_event.record()
        start = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = step(batch)
        if cuda:
            end_event.record()
        syncs = sum("synchroniz" in str(w.message) for w in caught)
        records.append((start, time.perf_counter(), start_event, end_event, syncs))
        return result

    trainer.train_step = timed
    if cuda:
        torch.cuda.reset_peak_memory_stats(trainer.device)
        torch.cuda.set_sync_debug_mode("warn")
    try:
        result = trainer.train()
    finally:
        if cuda:
            torch.cuda.set_sync_debug_mode("default")
    if cuda:
        torch.cuda.synchronize(trainer.device)
    run_seconds = time.perf_counter() - run_start
    measured = records[args.skip :] if len(records) > args.skip else records
    wall = measured[-1][1] - measured[0][0]
    # The step-to-step interval includes waiting for the loader; its median leaves out the epoch ends (a
    # checkpoint per epoch on a small synthetic split).
    intervals = [b[0] - a[0] for a, b in zip(measured, measured[1:])] or [measured[0][1] - measured[0][0]]
    row = {
        "config": config,
        "amp": amp,
        "steps": result["step"],
        "skipped": result["nonfinite_steps"],
        "img_s": args.batch_size / statistics.median(intervals),
        "mean_img_s": len(measured) * args.batch_size / wall,
        "run_s": run_seconds,
        "checkpoint": newest_checkpoint(out) is not None,
        "validated": bool(result["val"]),
        "util": "n/a",
        "syncs": "n/a",
        "peak": "n/a",
    }
    if cuda:
        busy = sum(s.elapsed_time(e) for _, _, s, e, _ in measured) / 1000
        counts = [r[4] for r in measured]
        row.update(
            util=f"{100 * busy / wall:.0f} %",
            syncs=f"{statistics.median(counts):g} (max {max(counts)})",
            peak=f"{torch.cuda.max_memory_allocated(trainer.device) / 2**30:.2f} GiB",
        )
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--configs", nargs="+", default=["monodepth2", "monodepth2_wcl"])
    parser.add_argument("--amp", nargs="+", default=["none", "bf16"], help="train.amp values to run")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--skip", type=int, default=10, help="first steps left out of the rates")
    parser.add_argument("--batch_size", type=int, default=12)
    parser.add_argument("--workers", type=int, default=8)
    parser.add_argument("--size", default="640x192", help="training WxH (the prepared cache's size)")
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--data", default=str(REPO / "data" / "gpu_check_kitti"))
    parser.add_argument("--synthetic", default="375x1242x40", help="HEIGHTxWIDTHxFRAMES of the generated data")
    parser.add_argument("--val_batches", type=int, default=5)
    parser.add_argument("--log_every", type=int, default=50)
    parser.add_argument("--overrides", nargs="*", default=[], help="extra dotted overrides for every run")
    parser.add_argument("--dry", action="store_true", help="the CPU at a tiny size (CI)")
    args = parser.parse_args()
    if args.dry:
        args.device, args.size, args.synthetic, args.batch_size = "cpu", "96x64", "64x192x8", 2
        args.steps, args.skip, args.workers, args.val_batches, args.log_every = 2, 0, 1, 1, 100
    prepare_data(args)
    print(
        f"torch {torch.__version__}, device {args.device}"
        f"{' ' + torch.cuda.get_device_name() if args.device.startswith('cuda') else ''}, {args.size}, batch "
        f"{args.batch_size}, {args.workers} workers, {args.steps} steps (rates from step {args.skip + 1})\n"
    )
    print(
        "| config | amp | steps (skipped) | images / s (median step; mean) | GPU utilisation | host syncs / step "
        "| peak GPU memory | run s (set-up, validation, checkpoint) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="gpu_train_check_") as tmp:
        for config in args.configs:
            for amp in args.amp:
                row = measure(config, amp, args, Path(tmp) / f"{config}_{amp}")
                extras = ", ".join(k for k in ("validated", "checkpoint") if row[k]) or "no validation, no checkpoint"
                print(
                    f"| {config} | {amp} | {row['steps']} ({row['skipped']}) | {row['img_s']:.1f}; "
                    f"{row['mean_img_s']:.1f} | {row['util']} "
                    f"| {row['syncs']} | {row['peak']} | {row['run_s']:.0f} ({extras}) |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
