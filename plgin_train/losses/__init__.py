"""Losses: registered loss modules (see ``build.py`` for the contract)."""

from plgin_train.losses.build import LOSSES, Loss, build_loss

__all__ = ["LOSSES", "Loss", "build_loss"]
