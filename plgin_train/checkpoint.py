"""Checkpoint files: atomic writes, RNG states as plain data, and safe loading with ``weights_only=True``.

A checkpoint (``checkpoints/step_<N>.pt``, written by the trainer) is a dict of tensors and plain Python
values (numbers, strings, lists, dicts) only: ``model``, ``optimizer``, ``scheduler``, ``scaler``, ``step``,
``epoch``, ``batch_in_epoch``, ``nonfinite_total``, ``rng`` (:func:`capture_rng_state`), ``config`` (the resolved
config as a dict) and ``format`` (:data:`FORMAT`). So every load uses ``torch.load(..., weights_only=True)``,
which refuses pickled objects instead of running code from the file: opening a checkpoint from elsewhere
cannot execute anything. Checkpoints of format 1 (before this module) pickled the numpy RNG state and cannot
be opened this way; :func:`read_checkpoint` says so.

Writes go to ``<name>.tmp`` and are renamed into place (:func:`write_checkpoint`), so a kill mid-write leaves
the previous checkpoints intact and at most one temporary file, which :func:`remove_stale_temporaries`
deletes when the next run starts.
"""

from __future__ import annotations

import os
import random
import re
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import torch

#: Version of the checkpoint layout. 1: numpy RNG state pickled (not loadable with weights_only); 2: plain data.
FORMAT = 2
#: Suffix of a checkpoint being written.
TEMPORARY_SUFFIX = ".tmp"
#: Folder of a run's checkpoints, and their file names: ``step_<N>.pt`` with N zero-padded to 8 digits, so that
#: name order is step order.
CHECKPOINT_FOLDER = "checkpoints"
CHECKPOINT_GLOB = "step_*.pt"


class CheckpointError(ValueError):
    """A checkpoint cannot be used: unreadable (truncated, corrupt), unsafe (pickled objects), foreign or
    from another format version. The message names the file."""


# ------------------------------------------------------------------------------------------------ file names
def checkpoint_name(step: int) -> str:
    """``step_<step>.pt``, the step zero-padded to 8 digits."""
    return f"step_{step:08d}.pt"


def run_checkpoints(run_dir: str | Path) -> list[Path]:
    """The ``checkpoints/step_*.pt`` of a run folder, oldest first (empty when there are none)."""
    folder = Path(run_dir) / CHECKPOINT_FOLDER
    return sorted(folder.glob(CHECKPOINT_GLOB)) if folder.is_dir() else []


def newest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest ``checkpoints/step_*.pt`` of a run folder, or None."""
    found = run_checkpoints(run_dir)
    return found[-1] if found else None


# ------------------------------------------------------------------------------------------------ RNG states
def capture_rng_state() -> dict[str, Any]:
    """The torch (CPU and CUDA), numpy and ``random`` generator states as tensors and plain values.

    Returns:
        ``{"torch": uint8 tensor, "cuda": [uint8 tensor per device], "numpy": {...}, "python": {...}}``; numpy's
        MT19937 key (624 uint32) and Python's state (625 ints) are int64 tensors, lossless for 32-bit words.
    """
    name, key, position, has_gauss, cached_gaussian = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": {
            "bit_generator": str(name),
            "key": torch.from_numpy(np.asarray(key, dtype=np.int64)),
            "position": int(position),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached_gaussian),
        },
        "python": {
            "version": int(version),
            "internal": torch.tensor(internal, dtype=torch.int64),
            "gauss_next": gauss_next,
        },
    }


def restore_cuda_rng_states(states: list[torch.Tensor]) -> None:
    """Restore the saved CUDA generator states of the devices that exist here, and warn once about the rest.

    A run saved on N GPUs can resume on fewer (or on the CPU): device i gets saved state i for every visible
    device i < N; the states of devices that are not visible cannot be restored, so the warning names them
    (the random draws on those devices, such as tie-break noise, then differ from an uninterrupted run).
    """
    if not states:
        return
    visible = torch.cuda.device_count() if torch.cuda.is_available() else 0
    for index, cuda_state in enumerate(states[:visible]):
        torch.cuda.set_rng_state(cuda_state.cpu(), index)
    if len(states) > visible:
        warnings.warn(
            f"the checkpoint holds CUDA RNG states of {len(states)} device(s), {visible} visible here: restored "
            f"{min(visible, len(states))}, the states of devices {visible}..{len(states) - 1} were not restored",
            stacklevel=2,
        )


def restore_rng_state(state: dict[str, Any]) -> None:
    """Set every generator back to a :func:`capture_rng_state` result (CUDA states only where CUDA exists)."""
    torch.set_rng_state(state["torch"].cpu())
    restore_cuda_rng_states(state["cuda"])
    numpy_state = state["numpy"]
    np.random.set_state(
        (
            numpy_state["bit_generator"],
            numpy_state["key"].cpu().numpy().astype(np.uint32),
            numpy_state["position"],
            numpy_state["has_gauss"],
            numpy_state["cached_gaussian"],
        )
    )
    python_state = state["python"]
    random.setstate((python_state["version"], tuple(python_state["internal"].tolist()), python_state["gauss_next"]))


# ------------------------------------------------------------------------------------------------ files
def write_checkpoint(state: dict[str, Any], path: str | Path) -> Path:
    """Save ``state`` (plus ``format``) to ``path`` atomically: ``<path>.tmp``, then a rename."""
    path = Path(path)
    temporary = path.with_name(path.name + TEMPORARY_SUFFIX)
    torch.save({**state, "format": FORMAT}, temporary)
    os.replace(temporary, path)
    return path


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Delete ``*.pt.tmp`` files of ``folder`` (left by a kill during :func:`write_checkpoint`); returns them."""
    folder = Path(folder)
    stale = sorted(folder.glob(f"*.pt{TEMPORARY_SUFFIX}")) if folder.is_dir() else []
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


def read_checkpoint(
    path: str | Path, map_location: str | torch.device = "cpu", required: Iterable[str] = ("model", "config")
) -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True`` and check it holds the ``required`` keys.

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError: the file is truncated or corrupt, holds pickled objects (a format-1 checkpoint or a
            foreign file), is not a dict with the ``required`` keys, or has a newer format.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # torch.load raises pickle, zip, EOF and runtime errors alike for bad files
        raise CheckpointError(_load_failure(path, error)) from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path} is not a plgin-train checkpoint (it holds a {type(state).__name__}, not a dict)")
    missing = [key for key in required if key not in state]
    if missing:
        found = ", ".join(sorted(map(str, state))[:8]) or "nothing"
        raise CheckpointError(
            f"{path} is not a plgin-train checkpoint (missing {', '.join(repr(k) for k in missing)}; found: {found})"
        )
    if int(state.get("format", FORMAT)) > FORMAT:
        raise CheckpointError(
            f"{path} has checkpoint format {state['format']}, newer than this version's {FORMAT}: update plgin-train"
        )
    return state


def _load_failure(path: Path, error: Exception) -> str:
    """A one-line reason why ``torch.load(path, weights_only=True)`` failed."""
    unsafe = re.search(r"Unsupported global: GLOBAL ([\w.]+)", str(error))
    if unsafe:
        return (
            f"{path} holds pickled Python objects ({unsafe.group(1)}), so it is not opened (checkpoints load "
            f"with weights_only=True): a checkpoint written before checkpoint format {FORMAT} (retrain it) or "
            "not a plgin-train checkpoint"
        )
    return (
        f"{path} is not a plgin-train checkpoint: not a readable torch.save file (truncated, corrupt or another format)"
    )
