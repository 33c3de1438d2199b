"""Loss registry and the loss contract.

A registered loss is an ``nn.Module`` subclass of ``Loss``:

* ``__init__(self, *, weight: float = ..., <its own typed keyword parameters>, frame_ids, scales)``:
  ``frame_ids`` and ``scales`` are injected by the framework from ``data.frame_ids`` / ``model.scales``
  (a loss that does not declare them does not get them); everything else comes from the YAML entry
  ``{name: ..., weight: ..., ...}`` and is validated against the signature at config load time.
* ``needs``: class attribute, a frozenset of ``plgin_train.schema`` constants the model must compute.
* ``forward(batch, outputs) -> dict[str, Tensor]``: named scalar terms, **already multiplied by their
  weights**; the trainer sums every term of every loss and logs each as ``<loss name>/<term>``.
  Auxiliary tensors for logging (not summed) go under keys starting with ``_`` (e.g. ``_automask``).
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
