"""monodepth2.yaml's training step against monodepth2's own trainer, pinned by recorded numbers.

``tests/fixtures/monodepth2_steps.json`` holds what monodepth2's ``Trainer.process_batch`` and Adam gave for 3
steps from the project's initialisation copied into its networks, on one fixed batch, in float64, with the
``grid_sample`` of torch 0.4.1 (the command, monodepth2's commit and the torch version are in the file; see
``scripts/monodepth2_fixture.py``). The project's model and loss entries of ``monodepth2.yaml`` must reproduce
every step's total and the parameter checksums after it to 1e-10 relative.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "monodepth2_steps.json"


def _fixture_module():
    spec = importlib.util.spec_from_file_location("monodepth2_fixture", ROOT / "scripts" / "monodepth2_fixture.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_monodepth2_steps_equal_monodepth2s_own_trainer():
    recorded = json.loads(FIXTURE.read_text())["steps"]
    mine = _fixture_module().run_project(len(recorded))
    assert len(recorded) == 3
    for step, (theirs, ours) in enumerate(zip(recorded, mine)):
        assert ours["loss"] == pytest.approx(theirs["loss"], rel=1e-10), f"step {step}: total"
        for network, values in theirs["checksums"].items():
            assert ours["checksums"][network] == pytest.approx(values, rel=1e-10), f"step {step}: {network}"
    # the steps moved the weights, so the checksums compare trained parameters
    assert recorded[-1]["checksums"]["depth"][1] > recorded[0]["checksums"]["depth"][1] > 0
