"""Loss registry and the loss contract (docs/extending.md walks through adding one).

A registered loss is a subclass of ``Loss`` (an ``nn.Module``) decorated with ``@LOSSES.register("name")``.

Construction: ``__init__(self, *, weight=..., <its own keyword parameters>)``. The keys of the config entry
``{name: ..., weight: ..., ...}`` other than ``name`` are its keyword arguments: at config load every key is
checked against the signature (an unknown key fails naming ``losses.<i>.<key>``) and converted to the
parameter's annotation (``float``, ``bool``, ``Sequence[int]``, ...); a key left out takes the default. The
framework injects one keyword, ``frame_ids`` (``data.frame_ids``: 0, the target, first, then the source
offsets), passed only to a loss that declares it and never settable from the entry (``INJECTED_LOSS_KEYS`` in
``plgin_train.config``). Nothing else is injected: a loss that reads several scales declares its own ``scales``
parameter, set in its entry, whose default should match ``model.scales``'s (0, 1, 2, 3).

``needs``: a frozenset of ``plgin_train.schema`` constants (``DEPTH_ALL_FRAMES``, ``POSE_BOTH_DIRECTIONS``,
``FULL_RES_DEPTH``, ``EXPLAINABILITY_MASK``), a class attribute, or an instance attribute set in ``__init__``
when it depends on a parameter. The trainer passes the union of every loss's ``needs`` to the model, which
computes those outputs once per step.

``forward(batch, outputs) -> dict[str, Tensor]``: both dicts are keyed as ``plgin_train.schema`` describes.
``batch`` holds ``("color", f, s)``, ``("color_aug", f, 0)``, ``("K", s)``, ``("inv_K", s)`` for every frame
id ``f`` and scales 0-3; ``outputs`` holds ``("disp", 0, s)``, ``("depth", 0, s)`` for every scale of
``model.scales`` and ``("T", 0, f)`` for every source ``f``, plus what ``needs`` asks for (other frames'
depth, ``("T", f, 0)``, ``("depth_full", f, s)``, ``("exp_mask", f, s)``); read them with
``losses.common.fetch`` (a missing key fails naming the loss) and intrinsics with
``losses.common.fetch_intrinsics`` (the pose network's learned ones when it predicts them). It returns named
0-d tensors, **already multiplied by the loss's weight**: the trainer applies no weight, it sums every term
of every loss into the step's total and logs each as ``<label>/<term>``, the label being the loss name (with
``_<k>`` appended when the name appears more than once in ``losses``). Keys starting with ``_`` are auxiliary
tensors for the TensorBoard images (e.g. ``_automask``), neither summed nor logged as scalars.

Precision and steps: ``compute_loss_terms`` (``plgin_train.trainer``) casts half-precision outputs to float32 and
runs every loss with autocast disabled, so a loss computes in float32 also under ``train.amp``. The same call
serves the training steps (with gradients) and validation (``model.eval()``, no gradients); a non-finite term
makes the trainer skip the step. The optimiser holds the model's parameters only: a loss's own parameters are
not trained.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from plgin_train.registry import LOSSES, ConfigError


class Loss(nn.Module):
    """Base class of registered losses (see the module docstring for the contract)."""

    needs: frozenset[str] = frozenset()

    def forward(self, batch: dict, outputs: dict) -> dict[str, torch.Tensor]:  # pragma: no cover - interface
        raise TypeError(f"{type(self).__name__} must implement forward(batch, outputs)")


def build_loss(spec: dict[str, Any], where: str, **injected: Any) -> Loss:
    """Build a loss from a config entry ``{name: ..., weight: ..., **params}`` (see module docstring)."""
    params = dict(spec)
    name = params.pop("name", None)
    if name is None:
        raise ConfigError(f"{where}: missing 'name' (registered losses: {', '.join(LOSSES.names())})")
    return LOSSES.build(name, params, where=where, **injected)
