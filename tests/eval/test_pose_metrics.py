"""ATE over 5-frame snippets: exact predictions, scale invariance, hand arithmetic and the chaining order."""

from __future__ import annotations

import json
import math
import sys
import types

import numpy as np
import pytest
import torch

from plgin_train.eval.pose import (
    compute_ate,
    evaluate_pose,
    load_gt_poses,
    main,
    relative_poses,
    snippet_positions,
)


def _rotation(axis: str, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    rotation = np.eye(3)
    rotation[i, i], rotation[i, j], rotation[j, i], rotation[j, j] = c, -s, s, c
    return rotation


def _trajectory(n_frames: int, seed: int = 0) -> np.ndarray:
    """(N, 4, 4) absolute poses from random steps turning about all three axes, so steps do not commute."""
    rng = np.random.default_rng(seed)
    poses = [np.eye(4)]
    for _ in range(n_frames - 1):
        step = np.eye(4)
        step[:3, :3] = (
            _rotation("x", rng.normal(0, 0.2)) @ _rotation("y", rng.normal(0, 0.3)) @ _rotation("z", rng.normal(0, 0.2))
        )
        step[:3, 3] = rng.normal(0, 0.5, 3) + np.array([0.0, 0.0, 1.0])
        poses.append(poses[-1] @ step)
    return np.stack(poses)


def test_relative_poses_are_inverse_of_t_times_t_plus_one() -> None:
    poses = _trajectory(4)
    relatives = relative_poses(poses)
    assert relatives.shape == (3, 4, 4)
    for t in range(3):
        np.testing.assert_allclose(poses[t] @ relatives[t], poses[t + 1], atol=1e-12)


def test_chaining_order_matches_absolute_poses() -> None:
    """Positions of frames i..i+4 in frame i are the translations of inv(P_i) P_{i+k}. Right-multiplying the
    steps reproduces them; left-multiplying (Q_{k+1} = rel_k Q_k) does not when the steps turn about
    different axes."""
    poses = _trajectory(8, seed=3)
    relatives = relative_poses(poses)
    start = 2
    expected = np.stack([(np.linalg.inv(poses[start]) @ poses[start + k])[:3, 3] for k in range(5)])
    positions = snippet_positions(relatives[start : start + 4])
    np.testing.assert_allclose(positions, expected, atol=1e-10)

    left = [np.eye(4)]
    for relative in relatives[start : start + 4]:
        left.append(relative @ left[-1])
    left_positions = np.stack([pose[:3, 3] for pose in left])
    assert np.abs(left_positions - expected).max() > 0.05


def test_ate_by_hand() -> None:
    """gt = (0, 0, k) for k = 0..4; pred equal but pred[4] = (1, 0, 4). The first points coincide (no offset).
    s = sum(gt . pred) / sum(pred^2) = 30 / 31. Residuals s pred - gt: (0, 0, k (s - 1)) for k = 1..3 and
    (s, 0, 4 (s - 1)) for k = 4, so sum^2 = 30 (s - 1)^2 + s^2 = 30/961 + 900/961 = 30/31 and
    ATE = sqrt(30/31) / 5."""
    gt = np.array([[0.0, 0.0, k] for k in range(5)])
    pred = gt.copy()
    pred[4, 0] = 1.0
    assert compute_ate(gt, pred) == pytest.approx(math.sqrt(30 / 31) / 5)
    # A global offset of the prediction is removed by the first-point alignment, a global scale by s.
    assert compute_ate(gt, 2.5 * pred + np.array([3.0, -1.0, 7.0])) == pytest.approx(math.sqrt(30 / 31) / 5)
    assert compute_ate(gt, 0.5 * gt) == pytest.approx(0.0, abs=1e-12)
    # No predicted motion: every scale gives sqrt(0 + 1 + 4 + 9 + 16) / 5.
    assert compute_ate(gt, np.zeros((5, 3))) == pytest.approx(math.sqrt(30) / 5)


def test_gt_deltas_give_zero_ate() -> None:
    gt = _trajectory(12, seed=1)
    result = evaluate_pose(gt, relative_poses(gt))
    assert result["ate_mean"] == pytest.approx(0.0, abs=1e-10)
    assert result["ate_std"] == pytest.approx(0.0, abs=1e-10)
    assert result["n_snippets"] == 12 - 5 + 1


def test_scaled_translations_give_zero_ate() -> None:
    """Snippet positions are sums of rotated translations, linear in the translations: scaling every step's
    translation by 0.3 scales each snippet by 0.3, which the per-snippet scale s undoes."""
    gt = _trajectory(10, seed=2)
    pred = relative_poses(gt)
    pred[:, :3, 3] *= 0.3
    assert evaluate_pose(gt, pred)["ate_mean"] == pytest.approx(0.0, abs=1e-10)


def test_perturbed_prediction_matches_independent_computation() -> None:
    """One step (t = 4) gets an extra 0.4 m sideways. Expected values from absolute predicted poses
    A_0 = I, A_{t+1} = A_t rel_t, positions (inv(A_i) A_{i+k}) translations, and the ATE formula in plain numpy;
    snippets starting at 0..N-5, mean and population std."""
    gt = _trajectory(9, seed=4)
    pred = relative_poses(gt)
    pred[4, 0, 3] += 0.4
    absolute = [np.eye(4)]
    for relative in pred:
        absolute.append(absolute[-1] @ relative)
    errors = []
    for i in range(len(gt) - 4):
        g = np.stack([(np.linalg.inv(gt[i]) @ gt[i + k])[:3, 3] for k in range(5)])
        p = np.stack([(np.linalg.inv(absolute[i]) @ absolute[i + k])[:3, 3] for k in range(5)])
        p = p + (g[0] - p[0])
        s = np.sum(g * p) / np.sum(p**2)
        errors.append(np.sqrt(np.sum((s * p - g) ** 2)) / 5)
    result = evaluate_pose(gt, pred)
    assert result["n_snippets"] == 5
    assert result["ate_mean"] == pytest.approx(np.mean(errors), rel=1e-9)
    assert result["ate_std"] == pytest.approx(np.std(errors), rel=1e-9)
    assert result["ate_mean"] > 0.01


def test_bad_inputs() -> None:
    gt = _trajectory(6)
    with pytest.raises(ValueError, match="4 predicted relative poses for 6 ground-truth frames: expected 5"):
        evaluate_pose(gt, relative_poses(gt)[:4])
    with pytest.raises(ValueError, match=r"must be \(N, 4, 4\)"):
        evaluate_pose(gt, relative_poses(gt)[:, :3])
    bad = relative_poses(gt)
    bad[2, 0, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        evaluate_pose(gt, bad)
    with pytest.raises(ValueError, match="fewer than one snippet"):
        evaluate_pose(gt[:3], relative_poses(gt[:3]))
    with pytest.raises(ValueError, match=r"both be \(L, 3\)"):
        compute_ate(np.zeros((5, 3)), np.zeros((4, 3)))


def test_cli_on_synthetic_odometry(synthetic_odom_root, tmp_path) -> None:
    """GT deltas of the test sequence saved as predictions give ATE 0 over N - 4 snippets and the JSON; a
    prediction one transform short is an error naming both lengths."""
    sequence = sorted((synthetic_odom_root / "splits").glob("test_files_*.txt"))[-1].stem.split("_")[-1]
    gt = load_gt_poses(synthetic_odom_root, sequence)
    np.save(tmp_path / "pred.npy", relative_poses(gt))
    out = tmp_path / "ate.json"
    result = main(
        [
            "--data_path",
            str(synthetic_odom_root),
            "--sequence",
            sequence,
            "--pred_poses",
            str(tmp_path / "pred.npy"),
            "--json",
            str(out),
        ]
    )
    assert result["metrics"]["ate_mean"] == pytest.approx(0.0, abs=1e-9)
    assert result["metrics"]["n_snippets"] == len(gt) - 4
    assert json.loads(out.read_text()) == result
    np.save(tmp_path / "short.npy", relative_poses(gt)[:-1])
    with pytest.raises(SystemExit, match=f"{len(gt) - 2} predicted relative poses for {len(gt)} ground-truth"):
        main(
            [
                "--data_path",
                str(synthetic_odom_root),
                "--sequence",
                sequence,
                "--pred_poses",
                str(tmp_path / "short.npy"),
            ]
        )


def test_cli_checkpoint_hook(synthetic_odom_root, monkeypatch) -> None:
    """With --checkpoint the CLI calls predict_snippet_poses(checkpoint, data_path, sequence, device), the device
    resolved, and evaluates the snippets."""
    args = ["--data_path", str(synthetic_odom_root), "--sequence", "2", "--checkpoint", "run", "--device", "cpu"]
    calls = []

    def predict_snippet_poses(checkpoint, data_path, sequence, device):
        calls.append((checkpoint, data_path, sequence, device))
        gt = load_gt_poses(data_path, sequence)
        return np.stack([np.linalg.inv(gt[i]) @ gt[i : i + 5] for i in range(len(gt) - 4)])

    module = types.ModuleType("plgin_train.eval.predict")
    module.predict_snippet_poses = predict_snippet_poses
    monkeypatch.setitem(sys.modules, "plgin_train.eval.predict", module)
    result = main(args)
    assert calls == [("run", str(synthetic_odom_root), "2", torch.device("cpu"))]
    assert result["metrics"]["ate_mean"] == pytest.approx(0.0, abs=1e-9)
    assert result["sequence"] == "02"
