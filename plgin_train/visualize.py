"""Pictures of depth for people: disparity colour maps and the TensorBoard images of training.

Used by the trainer (TensorBoard) and by prediction (``<stem>_disp.png``), so that both show the same colours.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

#: Disparity percentile mapped to the top of the colour map (robust to a few very near pixels).
COLORMAP_PERCENTILE = 95.0


def colormap(disp: torch.Tensor) -> torch.Tensor:
    """(1, H, W) disparity -> (3, H, W) magma-like colours in [0, 1] (no matplotlib needed)."""
    x = disp[0]
    x = (x - x.min()) / (x.max() - x.min() + 1e-8)
    red = torch.clamp(1.5 * x, 0, 1)
    green = torch.clamp(1.5 * x - 0.5, 0, 1)
    blue = torch.clamp(0.4 + 0.6 * torch.sin(math.pi * x), 0, 1) * (1 - 0.5 * x)
    return torch.stack([red, green, blue])


def colorize_disparity(disp: np.ndarray) -> np.ndarray:
    """Colour-map a disparity for display: near = bright.

    The range ``[min, 95th percentile]`` is stretched to [0, 1] (clipped above), then mapped with
    matplotlib's ``magma`` when matplotlib is installed, else with the built-in magma-like map of
    :func:`colormap`.

    Args:
        disp: (H, W) disparity.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    disp = np.asarray(disp, dtype=np.float64)
    low, high = float(disp.min()), float(np.percentile(disp, COLORMAP_PERCENTILE))
    normalised = np.clip((disp - low) / max(high - low, 1e-12), 0.0, 1.0)
    try:
        from matplotlib import colormaps
    except ImportError:
        rgb = colormap(torch.from_numpy(normalised)[None]).permute(1, 2, 0).numpy()
    else:
        rgb = colormaps["magma"](normalised)[..., :3]
    return (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def add_training_images(writer: Any, step: int, batch: dict, outputs: dict, aux: dict) -> None:
    """Write the first sample's training images to TensorBoard: the target frame, its disparity colour map and,
    where a loss reported them, the automask and the warped source.

    Args:
        writer: a ``torch.utils.tensorboard.SummaryWriter``.
        step: the global step.
        batch: the batch (``("color", 0, 0)``: (B, 3, H, W)).
        outputs: the model outputs (``("disp", 0, 0)``: (B, 1, H, W)).
        aux: the losses' auxiliary tensors (``_automask``, ``_warped``: (B, C, H, W)), as far as present.
    """
    writer.add_image("train/color", batch[("color", 0, 0)][0].clamp(0, 1), step)
    writer.add_image("train/disp", colormap(outputs[("disp", 0, 0)][0].detach().float()), step)
    if "_automask" in aux:
        writer.add_image("train/automask", aux["_automask"][0].detach().float(), step)
    if "_warped" in aux:
        writer.add_image("train/warped_source", aux["_warped"][0].detach().float().clamp(0, 1), step)
