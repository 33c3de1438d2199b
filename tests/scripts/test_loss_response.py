"""scripts/loss_response.py: the changed outputs by hand, and the responses a global scale must give."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from plgin_train.config import load_config
from plgin_train.losses.build import build_loss
from plgin_train.model import build_model
from plgin_train.trainer import Trainer, compute_loss_terms
from tests.test_trainer import tiny_overrides

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "loss_response.py"


def _script():
    spec = importlib.util.spec_from_file_location("loss_response", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_changed_outputs_by_hand() -> None:
    """Depths 1, 2, 4 (median 2): stretch 1 gives d^2 / 2 = 0.5, 2, 8; scale 3 gives 3, 6, 12 and triples the
    translation, not the rotation; the disparity is left as it is."""
    changed_outputs = _script().changed_outputs
    depth = torch.tensor([1.0, 2.0, 4.0]).view(1, 1, 1, 3)
    transform = torch.eye(4)[None].clone()
    transform[0, :3, :3] = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    transform[0, :3, 3] = torch.tensor([0.5, -1.0, 2.0])
    disp = torch.rand(1, 1, 1, 3)
    outputs = {("depth", 0, 0): depth, ("depth_full", 0, 1): depth, ("T", 0, 1): transform, ("disp", 0, 0): disp}
    stretched = changed_outputs(outputs, stretch=1.0)
    torch.testing.assert_close(stretched[("depth", 0, 0)].flatten(), torch.tensor([0.5, 2.0, 8.0]))
    torch.testing.assert_close(stretched[("depth_full", 0, 1)].flatten(), torch.tensor([0.5, 2.0, 8.0]))
    assert stretched[("T", 0, 1)] is transform
    scaled = changed_outputs(outputs, scale=3.0)
    torch.testing.assert_close(scaled[("depth", 0, 0)].flatten(), torch.tensor([3.0, 6.0, 12.0]))
    torch.testing.assert_close(scaled[("T", 0, 1)][0, :3, 3], torch.tensor([1.5, -3.0, 6.0]))
    torch.testing.assert_close(scaled[("T", 0, 1)][0, :3, :3], transform[0, :3, :3])
    assert scaled[("disp", 0, 0)] is disp and outputs[("depth", 0, 0)] is depth


def test_responses_to_a_global_scale(synthetic_raw_root, tmp_path) -> None:
    """A scene at twice the scale (depths and translations): the photometric terms and the scale-aware WCL do
    not change; the paper's WCL with eps 4 x 1e-3 gives 4 x the value of eps 1e-3 on the unscaled scene (the
    Gibbs kernel is the same, the cost four times larger). The unchanged column is the losses on the model's
    outputs with the same random draws."""
    script = _script()
    cfg = load_config(None, tiny_overrides(synthetic_raw_root, tmp_path))
    torch.manual_seed(0)
    model = build_model(cfg)
    common = {"name": "wcl", "n_c": 8, "n_r": 8, "n_iters": 20}
    batches = script.load_batches(cfg, 1, 2, torch.device("cpu"))

    def responses(extra: dict[str, dict]) -> tuple[list, list[str], dict]:
        # each call draws the same random numbers for the losses at the same position (WCL's grid offsets)
        specs = [*cfg.losses, *extra.values()]
        losses = [build_loss(spec, f"losses.{i}", frame_ids=cfg.data.frame_ids) for i, spec in enumerate(specs)]
        labels = [entry["name"] for entry in cfg.losses] + list(extra)
        return losses, labels, script.loss_response(model, losses, labels, batches, stretches=[0.1], scales=[2.0])

    losses, labels, totals = responses(
        {"paper": {**common, "eps": 1e-3}, "scale_aware": {**common, "normalize": "mean_depth"}}
    )
    *_, totals_x4 = responses({"paper": {**common, "eps": 4e-3}})
    assert list(totals) == ["as predicted", "stretch +0.1", "scale 2"]
    plain, scaled = totals["as predicted"], totals["scale 2"]
    assert scaled["monodepth2_photometric/photometric"] == pytest.approx(
        plain["monodepth2_photometric/photometric"], rel=1e-4
    )
    assert scaled["scale_aware/wcl"] == pytest.approx(plain["scale_aware/wcl"], rel=1e-4)
    assert totals_x4["scale 2"]["paper/wcl"] == pytest.approx(4 * plain["paper/wcl"], rel=1e-4)
    assert scaled["paper/wcl"] > 1.05 * plain["paper/wcl"]  # the paper's loss grows with the scene
    assert totals["stretch +0.1"]["scale_aware/wcl"] != pytest.approx(plain["scale_aware/wcl"], rel=1e-2)
    needs = set().union(*(loss.needs for loss in losses))
    with torch.no_grad():
        torch.manual_seed(0)
        _, direct, _ = compute_loss_terms(losses, labels, batches[0], model.eval()(batches[0], needs))
    assert {k: float(v) for k, v in direct.items()} == pytest.approx(plain, rel=1e-6)
    # with the batches' statistics: the train-mode losses, and the running statistics are left as they were
    before = {k: v.clone() for k, v in model.state_dict().items()}
    trained = script.loss_response(model, losses, labels, batches, [], [], train_mode=True)["as predicted"]
    with torch.no_grad():
        torch.manual_seed(0)
        _, direct, _ = compute_loss_terms(losses, labels, batches[0], model.train()(batches[0], needs))
    assert {k: float(v) for k, v in direct.items()} == pytest.approx(trained, rel=1e-6)
    assert trained != pytest.approx(plain, rel=1e-6)
    model.load_state_dict(before)
    script.loss_response(model, losses, labels, batches, [], [], train_mode=True)
    assert all(torch.equal(before[k], v) for k, v in model.state_dict().items()) and not model.training


def test_table_from_a_checkpoint(synthetic_raw_root, tmp_path, capsys) -> None:
    """The command on a trainer checkpoint, with another config's losses: one table with a row per term."""
    Trainer(load_config(None, tiny_overrides(synthetic_raw_root, tmp_path / "run")), progress=False).save_checkpoint()
    script = _script()
    script.main(
        ["--checkpoint", str(tmp_path / "run"), "--losses_from", "quickstart_wcl_mean_depth", "--batches", "1"]
        + ["--stretch=-0.05", "--scale", "0.5"]
    )
    printed = capsys.readouterr().out
    assert "| term | as predicted | stretch -0.05 | scale 0.5 |" in printed
    wcl_row = next(line for line in printed.splitlines() if line.startswith("| wcl/wcl |"))
    assert wcl_row.endswith("| +0.00 % |")  # the scale-aware WCL does not see the scale
    with pytest.raises(SystemExit, match="no checkpoint at .*nowhere"):
        script.main(["--checkpoint", str(tmp_path / "nowhere")])
