"""The example loss of docs/extending.md, loaded the documented way (the config's ``imports``), trained for two
steps on the session's synthetic data; and the discovery of the package's own loss modules."""

from __future__ import annotations

import pkgutil
import sys
from pathlib import Path

import pytest
import torch

import plgin_train.losses
from plgin_train.config import load_config
from plgin_train.registry import LOSSES, ConfigError
from plgin_train.trainer import Trainer
from tests.test_trainer import tiny_overrides

MODULE = "examples.losses.depth_prior"
NAME = "log_depth_gradient"
WEIGHT, SCALES = 0.05, [0, 2]


def two_step_overrides(root: Path, out: Path) -> list[str]:
    return tiny_overrides(
        root,
        out,
        "train.max_steps=2",
        "train.device=cpu",
        f"imports=[{MODULE}]",
        f"losses.2={{name: {NAME}, weight: {WEIGHT}, scales: {SCALES}}}",
    )


def by_hand(outputs: dict) -> torch.Tensor:
    """The example's value written out: weight times the mean over scales of the L1 log-depth gradients."""
    per_scale = []
    for s in SCALES:
        log_depth = torch.log(outputs[("depth", 0, s)].double())
        per_scale.append(torch.diff(log_depth, dim=3).abs().mean() + torch.diff(log_depth, dim=2).abs().mean())
    return WEIGHT * sum(per_scale) / len(per_scale)


def test_example_loss_trains_two_steps(synthetic_raw_root: Path, tmp_path: Path) -> None:
    assert NAME not in LOSSES
    trainer = Trainer(load_config(None, two_step_overrides(synthetic_raw_root, tmp_path)), progress=False)
    assert trainer.loss_names == ["monodepth2_photometric", "edge_aware_smoothness", NAME]
    recorded: list[tuple[dict, dict]] = []
    compute = trainer.compute_losses

    def recording(batch: dict, outputs: dict):
        total, terms, aux = compute(batch, outputs)
        if trainer.model.training:  # the training steps, not the validation at the end
            recorded.append(({k: v.detach() for k, v in outputs.items()}, {k: v.detach() for k, v in terms.items()}))
        return total, terms, aux

    trainer.compute_losses = recording
    results = trainer.train()
    assert results["step"] == 2 and results["nonfinite_steps"] == 0
    assert len(recorded) == 2
    for outputs, terms in recorded:
        value = terms[f"{NAME}/{NAME}"]
        assert torch.isfinite(value) and value > 0
        torch.testing.assert_close(value.double(), by_hand(outputs), rtol=1e-5, atol=0.0)


def test_an_import_that_fails_names_the_key() -> None:
    with pytest.raises(ConfigError, match=r"^'imports.0': cannot import module 'examples.losses.no_such_loss'"):
        load_config(None, ["imports=[examples.losses.no_such_loss]"])


def test_every_module_of_the_losses_package_is_imported() -> None:
    """A loss file dropped into plgin_train/losses registers without an import line anywhere."""
    names = [info.name for info in pkgutil.iter_modules(plgin_train.losses.__path__)]
    assert "wcl" in names and "common" in names
    assert all(f"plgin_train.losses.{name}" in sys.modules for name in names)
