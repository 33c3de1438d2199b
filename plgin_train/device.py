"""The device a command runs on, from its ``train.device`` / ``--device`` text."""

from __future__ import annotations

import re

import torch

from plgin_train.registry import ConfigError

#: The device names accepted everywhere (``train.device``, every tool's ``--device``).
DEVICE_CHOICES = "auto | cpu | cuda | cuda:N"


def resolve_device(name: str | torch.device, local_rank: int = 0, option: str = "device") -> torch.device:
    """The ``torch.device`` of a device name.

    ``auto`` is CUDA when a CUDA device is available, else the CPU; ``cuda`` is GPU ``local_rank`` (the process's
    own GPU under DDP, GPU 0 otherwise); ``cuda:N`` is GPU N; ``cpu`` the CPU.

    Args:
        name: ``auto``, ``cpu``, ``cuda``, ``cuda:N`` (or a ``torch.device``).
        local_rank: the GPU of plain ``cuda``.
        option: the setting named in error messages (``train.device``, ``--device``).

    Raises:
        ConfigError: another name, ``cuda`` without a CUDA device, or ``cuda:N`` beyond the devices present.
    """
    text = str(name)
    if text == "auto":
        text = "cuda" if torch.cuda.is_available() else "cpu"
    if not re.fullmatch(r"cpu|cuda(:\d+)?", text):
        raise ConfigError(f"'{option}': {text!r} is not a device ({DEVICE_CHOICES})")
    if text.startswith("cuda"):
        if not torch.cuda.is_available():
            remedy = f"{option} cpu" if option.startswith("--") else f"{option}=cpu"
            raise ConfigError(f"'{option}': {text!r} but no CUDA device is available (use {remedy})")
        if text == "cuda":
            text = f"cuda:{local_rank}"
        index = torch.device(text).index or 0
        if index >= torch.cuda.device_count():
            raise ConfigError(f"'{option}': {text!r} but only {torch.cuda.device_count()} CUDA device(s) exist")
    return torch.device(text)
