"""Which way each loss term pulls a trained model's depth: the terms re-evaluated on its own predictions, changed.

    python scripts/loss_response.py --checkpoint runs/<run>[/checkpoints/step_<N>.pt] [more ...]
                                    [--losses_from CONFIG] [--stretch -0.05,0.05] [--scale 0.5,2]
                                    [--batches 4] [--train_mode] [--data_path DIR] [--split DIR] [--device cpu]

For each checkpoint, on the first ``--batches`` batches of its config's validation split (no augmentation), the
networks run once (batch norm with its running statistics; ``--train_mode``: each batch's, as in training);
then every loss term is evaluated on those outputs as they are and with every predicted depth map (all frames
and scales, ``depth`` and ``depth_full``) changed:

* stretched, ``d * (d / median(d)) ** gamma`` per map: ``gamma > 0`` moves the far part of the image further
  away relative to the near part (the median depth stays), ``gamma < 0`` compresses it;
* scaled, ``k * d`` with every pose's translation also times ``k``: the same scene at another global scale, which
  no photometric term can tell apart.

One markdown table per checkpoint: each term's value, and its relative change under each modification. A term
that falls under ``gamma > 0`` rewards moving the far field away; one that falls under ``k < 1`` rewards a
smaller scene. The terms are summed over the batches; each evaluation draws the same random numbers (WCL's grid
offsets). Terms that read the disparity rather than the depth (the smoothness terms) see no change.

``--losses_from`` evaluates the losses of another config (a file or a config name such as
``quickstart_wcl_mean_depth``) on the checkpoint's predictions, e.g. the scale-aware WCL on a run trained
without it; the model computes what those losses need.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plgin_train.errors import add_debug_flag, one_line_errors  # noqa: E402


def changed_outputs(outputs: dict, stretch: float = 0.0, scale: float = 1.0) -> dict:
    """``outputs`` with every ``("depth", f, s)`` / ``("depth_full", f, s)`` map ``d`` replaced by
    ``scale * d * (d / median(d)) ** stretch`` (the median per batch item) and every ``("T", a, b)``
    translation multiplied by ``scale``; everything else shared."""
    changed = dict(outputs)
    for key, value in outputs.items():
        if not (isinstance(key, tuple) and torch.is_tensor(value)):
            continue
        if key[0] in ("depth", "depth_full"):
            median = value.flatten(1).median(dim=1).values.view(-1, *([1] * (value.dim() - 1)))
            changed[key] = scale * value * (value / median) ** stretch
        elif key[0] == "T" and scale != 1.0:
            transform = value.clone()
            transform[..., :3, 3] *= scale
            changed[key] = transform
    return changed


def loss_response(
    model: torch.nn.Module,
    losses: Sequence[torch.nn.Module],
    labels: Sequence[str],
    batches: Sequence[dict],
    stretches: Sequence[float],
    scales: Sequence[float],
    seed: int = 0,
    train_mode: bool = False,
) -> dict[str, dict[str, float]]:
    """Every loss term summed over ``batches``, on the model's outputs as they are (``"as predicted"``) and
    changed by each stretch (``"stretch +0.05"``) and scale (``"scale 2"``) of :func:`changed_outputs`.

    ``train_mode``: batch norm normalises with each batch's statistics, as in a training step (the running
    statistics are restored afterwards); otherwise with the running statistics, as at test time.

    Returns:
        ``{column: {"<label>/<term>": value}}``, the column ``"as predicted"`` first.
    """
    from plgin_train.trainer import compute_loss_terms

    needs = set().union(*(loss.needs for loss in losses))
    changes = {"as predicted": (0.0, 1.0)}
    changes.update({f"stretch {g:+g}": (g, 1.0) for g in stretches})
    changes.update({f"scale {k:g}": (0.0, k) for k in scales})
    totals: dict[str, dict[str, float]] = {column: {} for column in changes}
    saved = {k: v.clone() for k, v in model.state_dict().items()} if train_mode else None
    model.train(train_mode)
    with torch.no_grad():
        for batch in batches:
            outputs = model(batch, needs)
            for column, (stretch, scale) in changes.items():
                torch.manual_seed(seed)  # the same grid offsets (and any other draw) in every column
                _, terms, _ = compute_loss_terms(
                    list(losses), list(labels), batch, changed_outputs(outputs, stretch, scale)
                )
                for name, value in terms.items():
                    totals[column][name] = totals[column].get(name, 0.0) + float(value)
    if saved is not None:
        model.load_state_dict(saved)  # the batch-norm running statistics the forward passes updated
        model.eval()
    return totals


def format_table(totals: dict[str, dict[str, float]]) -> str:
    """Markdown: a row per term, its value as predicted, then its relative change per column."""
    columns = list(totals)
    base = totals[columns[0]]
    lines = [
        "| term | " + " | ".join([columns[0], *columns[1:]]) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for name, value in base.items():
        cells = [f"{value:.5g}"]
        for column in columns[1:]:
            other = totals[column][name]
            cells.append(f"{100 * (other - value) / abs(value):+.2f} %" if value != 0 else f"{other - value:+.3g}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def load_batches(cfg, count: int, batch_size: int, device: torch.device) -> list[dict]:
    """The first ``count`` batches of the config's validation split (its test split when it has none)."""
    from torch.utils.data import DataLoader

    from plgin_train.data.build import build_dataset, collate_batch
    from plgin_train.trainer import to_device

    try:
        dataset = build_dataset(cfg.data, "val", is_train=False)
    except FileNotFoundError as error:
        if "split file not found" not in str(error):
            raise
        dataset = build_dataset(cfg.data, "test", is_train=False, split=cfg.eval.split or cfg.data.split)
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=0, collate_fn=collate_batch)
    batches = []
    for batch in loader:
        if len(batches) == count:
            break
        batches.append(to_device(batch, device))
    return batches


def checkpoint_response(args: argparse.Namespace, checkpoint: str) -> str:
    from plgin_train.config import load_config
    from plgin_train.device import resolve_device
    from plgin_train.eval.predict import load_checkpoint_model
    from plgin_train.losses.build import build_loss
    from plgin_train.trainer import loss_labels

    device = resolve_device(args.device, option="--device")
    model, cfg = load_checkpoint_model(checkpoint, device)
    if args.data_path is not None:
        cfg.data.path = args.data_path
    if args.split is not None:
        cfg.data.split = args.split
    entries = load_config(args.losses_from).losses if args.losses_from else cfg.losses
    losses = [build_loss(e, f"losses.{i}", frame_ids=cfg.data.frame_ids).to(device) for i, e in enumerate(entries)]
    labels = loss_labels(entries)
    batches = load_batches(cfg, args.batches, args.batch_size or cfg.train.batch_size, device)
    totals = loss_response(model, losses, labels, batches, args.stretch, args.scale, train_mode=args.train_mode)
    source = f", losses of {args.losses_from}" if args.losses_from else ""
    source += ", batch statistics" if args.train_mode else ""
    images = sum(len(b[("color", 0, 0)]) for b in batches)
    return f"### {checkpoint}{source} ({images} validation samples)\n\n{format_table(totals)}\n"


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--checkpoint", nargs="+", required=True, help="run folders or checkpoint files")
    parser.add_argument("--losses_from", default=None, help="evaluate this config's losses instead of the run's")
    parser.add_argument("--stretch", type=floats, default=[-0.05, 0.05], help="gammas, comma-separated")
    parser.add_argument("--scale", type=floats, default=[0.5, 2.0], help="global scales k, comma-separated")
    parser.add_argument("--batches", type=int, default=4, help="validation batches to sum over")
    parser.add_argument("--batch_size", type=int, default=None, help="default: the config's train.batch_size")
    parser.add_argument("--data_path", default=None, help="data root (default: each checkpoint's config)")
    parser.add_argument("--split", default=None, help="split folder (default: the config's)")
    parser.add_argument(
        "--train_mode", action="store_true", help="batch norm with each batch's statistics, as in training"
    )
    parser.add_argument("--device", default="cpu")
    add_debug_flag(parser)
    args = parser.parse_args(argv)
    with one_line_errors(args.debug):
        for checkpoint in args.checkpoint:
            print(checkpoint_response(args, checkpoint))
    return 0


if __name__ == "__main__":
    sys.exit(main())
