"""What the experiments share: training a config into a run folder (or reusing / resuming what is there), the
length overrides of ``--steps``, and the markdown table rows of their reports."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from plgin_train.checkpoint import newest_checkpoint, read_checkpoint
from plgin_train.config import load_config

#: ``train.epochs`` of a run whose length ``--steps`` sets: more epochs than any run has, so that
#: ``train.max_steps`` ends it whatever the dataset's epoch length.
UNBOUNDED_EPOCHS = 1_000_000


def steps_overrides(steps: int | None) -> list[str]:
    """The overrides that make a run ``steps`` optimiser steps long whatever its config's ``train.epochs`` (a
    synthetic epoch is a few dozen steps); none for None (the config's own length)."""
    if steps is None:
        return []
    return [f"train.epochs={UNBOUNDED_EPOCHS}", f"train.max_steps={steps}"]


def checkpoint_step(path: Path) -> int:
    """The optimiser steps a checkpoint was saved after."""
    return int(read_checkpoint(path, required=("step",))["step"])


def finished_checkpoint(run_dir: Path, steps: int | None) -> Path | None:
    """The newest checkpoint of a finished run in ``run_dir``, else None: finished is ``steps`` steps or more,
    or without ``steps``, a ``metrics.json`` (the trainer writes it when training ends)."""
    existing = newest_checkpoint(run_dir)
    if existing is None:
        return None
    if steps is None:
        return existing if (run_dir / "metrics.json").is_file() else None
    return existing if checkpoint_step(existing) >= steps else None


def train_or_resume(
    label: str, config_file: Path, overrides: Sequence[str], run_dir: Path, steps: int | None, progress: bool = True
) -> Path:
    """Train a config into ``run_dir``, or reuse / resume what is there; returns the newest checkpoint.

    A finished run (:func:`finished_checkpoint`) is reused as it is; a run folder with an earlier checkpoint
    resumes from it (``train.resume=auto``), which continues exactly where it stopped. ``overrides`` must set
    ``output.dir`` to ``run_dir``.

    Raises:
        ValueError: the run ended before ``steps`` steps (its ``train.epochs`` is the limit).
    """
    from plgin_train.trainer import Trainer

    finished = finished_checkpoint(run_dir, steps)
    if finished is not None:
        print(f"[{label}] reusing {finished}", flush=True)
        return finished
    existing = newest_checkpoint(run_dir)
    overrides = list(overrides) + (["train.resume=auto"] if existing is not None else [])
    cfg = load_config(config_file, overrides)
    print(f"[{label}] training into {run_dir}" + (f" (resuming {existing.name})" if existing else ""), flush=True)
    Trainer(cfg, progress=progress).train()
    checkpoint = newest_checkpoint(run_dir)
    if checkpoint is None:
        raise RuntimeError(f"[{label}] training wrote no checkpoint under {run_dir / 'checkpoints'}")
    done = checkpoint_step(checkpoint)
    if steps is not None and done < steps:
        # Otherwise every later call would "resume" a run that cannot get longer and report it as finished.
        raise ValueError(
            f"[{label}] training ended after {done} of {steps} steps: train.epochs "
            f"({cfg.train.epochs}) is the limit; raise it"
        )
    return checkpoint


# ------------------------------------------------------------------------------------------------ reports
def md_row(cells: Sequence[str]) -> str:
    """One markdown table row."""
    return "| " + " | ".join(cells) + " |"


def md_header(cells: Sequence[str]) -> list[str]:
    """A markdown table's header row and its separator."""
    return [md_row(cells), "|" + "---|" * len(cells)]
