"""Checkpoint files: RNG states as plain data, weights_only loading, clear errors, stale temporaries."""

from __future__ import annotations

import random
import warnings

import numpy as np
import pytest
import torch

from plgin_train.checkpoint import (
    CheckpointError,
    capture_rng_state,
    checkpoint_name,
    newest_checkpoint,
    read_checkpoint,
    remove_stale_temporaries,
    restore_cuda_rng_states,
    restore_rng_state,
    run_checkpoints,
    write_checkpoint,
)


def draws() -> tuple:
    """One draw of each generator; numpy's gauss twice so that its cached second variate is exercised."""
    return (
        torch.rand(3).tolist(),
        np.random.rand(2).tolist(),
        np.random.randn(),
        np.random.randn(),
        random.random(),
        random.gauss(0, 1),
    )


def test_rng_state_round_trip_through_a_weights_only_file(tmp_path):
    """Restoring the captured state repeats exactly the draws that followed the capture, also after the state
    went through torch.save / torch.load(weights_only=True); the state is taken after one gauss draw, so
    numpy's cached Gaussian and Python's gauss_next are both set."""
    np.random.randn()
    random.gauss(0, 1)
    state = capture_rng_state()
    expected = draws()
    path = write_checkpoint({"rng": state}, tmp_path / "rng.pt")
    loaded = torch.load(path, weights_only=True)
    assert loaded["format"] == 2
    restore_rng_state(loaded["rng"])
    assert draws() == expected


@pytest.mark.parametrize("visible, restored", [(4, [0, 1, 2]), (2, [0, 1]), (0, [])])
def test_cuda_rng_states_restored_on_fewer_devices(monkeypatch, visible, restored):
    """A checkpoint from 3 GPUs resumed with 4, 2 or no visible devices: device i < min(3, visible) gets saved
    state i; the others' states are named in one warning, and nothing touches a device that does not exist."""
    states = [torch.full((4,), i, dtype=torch.uint8) for i in range(3)]
    calls = []
    monkeypatch.setattr(torch.cuda, "is_available", lambda: visible > 0)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: visible)
    monkeypatch.setattr(torch.cuda, "set_rng_state", lambda state, device: calls.append((device, int(state[0]))))
    if visible >= 3:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            restore_cuda_rng_states(states)
    else:
        with pytest.warns(
            UserWarning, match=f"3 device\\(s\\), {visible} visible.*devices {visible}..2 were not restored"
        ):
            restore_cuda_rng_states(states)
    assert calls == [(i, i) for i in restored]


def test_read_checkpoint_errors(tmp_path):
    good = write_checkpoint({"model": {"w": torch.ones(2)}, "config": {}}, tmp_path / "good.pt")
    assert read_checkpoint(good)["model"]["w"].tolist() == [1.0, 1.0]

    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(
        CheckpointError, match=r"truncated.pt is not a plgin-train checkpoint: not a readable torch.save file"
    ):
        read_checkpoint(truncated)

    # A format-1 checkpoint: the numpy RNG state pickled as numpy objects.
    old = tmp_path / "old.pt"
    torch.save({"model": {}, "config": {}, "rng": {"numpy": np.random.get_state()}}, old)
    with pytest.raises(CheckpointError, match=r"old.pt holds pickled Python objects \(numpy.*\), so it is not opened"):
        read_checkpoint(old)

    foreign = tmp_path / "resnet18.pth"
    torch.save({"conv1.weight": torch.zeros(1)}, foreign)
    with pytest.raises(
        CheckpointError,
        match=r"resnet18.pth is not a plgin-train checkpoint \(missing 'model', 'config'; found: conv1.weight\)",
    ):
        read_checkpoint(foreign)

    newer = tmp_path / "newer.pt"
    torch.save({"model": {}, "config": {}, "format": 99}, newer)
    with pytest.raises(CheckpointError, match="format 99, newer than this version's 2"):
        read_checkpoint(newer)

    with pytest.raises(FileNotFoundError, match="checkpoint not found: .*missing.pt"):
        read_checkpoint(tmp_path / "missing.pt")


def test_remove_stale_temporaries(tmp_path):
    (tmp_path / "step_00000004.pt").write_bytes(b"kept")
    (tmp_path / "step_00000005.pt.tmp").write_bytes(b"half a write")
    assert remove_stale_temporaries(tmp_path) == [tmp_path / "step_00000005.pt.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step_00000004.pt"]
    assert remove_stale_temporaries(tmp_path / "absent") == []


def test_run_checkpoints_are_in_step_order_and_the_newest_is_last(tmp_path):
    """Zero-padded names sort by step (step 100 after step 99); stray files and missing folders are ignored."""
    assert run_checkpoints(tmp_path) == [] and newest_checkpoint(tmp_path / "absent") is None
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    for step in (100, 99, 7):
        (folder / checkpoint_name(step)).write_bytes(b"")
    (folder / "notes.txt").write_text("")
    (folder / f"{checkpoint_name(200)}.tmp").write_bytes(b"")
    assert [p.name for p in run_checkpoints(tmp_path)] == ["step_00000007.pt", "step_00000099.pt", "step_00000100.pt"]
    assert newest_checkpoint(tmp_path) == folder / "step_00000100.pt"
