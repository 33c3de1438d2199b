"""Predicted poses: the file is checked before scoring, and non-rigid matrices are rejected."""

from __future__ import annotations

import numpy as np
import pytest

from plgin_train.eval.pose import evaluate_pose, evaluate_pose_snippets, load_predicted_poses


def _straight_line(n: int = 6) -> np.ndarray:
    """n poses 1 m apart along z (identity rotations)."""
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.arange(n)
    return poses


def _steps(n: int = 6) -> np.ndarray:
    steps = np.tile(np.eye(4), (n - 1, 1, 1))
    steps[:, 2, 3] = 1.0
    return steps


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda m: m * 0.0,
            r"pred_relatives\[0\] is not a rigid motion: "
            r"its rotation part is not orthonormal \(max \|R\^T R - I\| = 1\)",
        ),
        (
            lambda m: m @ np.diag([2.0, 1, 1, 1]),
            r"not orthonormal \(max \|R\^T R - I\| = 3\)",
        ),  # (2^2 - 1) on the diagonal
        (lambda m: m @ np.diag([-1.0, 1, 1, 1]), r"its rotation part has determinant -1, not \+1"),  # a reflection
        (
            lambda m: m + np.array([[0, 0, 0, 0]] * 3 + [[0, 0, 0.5, 0]]),
            r"its last row is not 0 0 0 1 \(max deviation 0\.5\)",
        ),
    ],
)
def test_non_rigid_predictions_are_rejected(change, message) -> None:
    """Changing step 3 of an exact prediction: all-zero, scaled, mirrored or non-affine matrices are not poses."""
    steps = _steps()
    assert evaluate_pose(_straight_line(), steps)["ate_mean"] == pytest.approx(0.0, abs=1e-12)
    steps[3] = change(steps[3])
    with pytest.raises(ValueError, match=message.replace(r"\[0\]", r"\[3\]")):
        evaluate_pose(_straight_line(), steps)


def test_non_rigid_snippets_are_rejected() -> None:
    snippets = np.tile(np.eye(4), (2, 5, 1, 1))
    snippets[1, 2, :3, :3] *= 1.01  # 1.01^2 - 1 = 0.0201 > the 1e-3 tolerance
    with pytest.raises(ValueError, match=r"snippet_poses\[1, 2\] is not a rigid motion"):
        evaluate_pose_snippets(_straight_line(), snippets)


def test_load_predicted_poses_says_what_was_expected(tmp_path) -> None:
    expected = r"expected an \.npy of \(N-1, 4, 4\) relative poses"
    np.savez(tmp_path / "poses.npz", poses=_steps())
    with pytest.raises(ValueError, match=rf"poses\.npz: {expected}.*found an \.npz archive \(keys: poses\)"):
        load_predicted_poses(tmp_path / "poses.npz")
    np.save(tmp_path / "flat.npy", _steps().reshape(5, 16))
    with pytest.raises(ValueError, match=rf"flat\.npy: {expected}.*found shape \(5, 16\)"):
        load_predicted_poses(tmp_path / "flat.npy")
    np.save(tmp_path / "text.npy", np.array([["a"] * 4] * 4)[None])
    with pytest.raises(ValueError, match=rf"text\.npy: {expected}.*found <U1 values"):
        load_predicted_poses(tmp_path / "text.npy")
    (tmp_path / "poses.txt").write_text("1 0 0 0\n")
    with pytest.raises(ValueError, match=rf"poses\.txt: {expected}.*cannot read it as \.npy"):
        load_predicted_poses(tmp_path / "poses.txt")
    np.save(tmp_path / "good.npy", _steps().astype(np.float32))
    np.testing.assert_array_equal(load_predicted_poses(tmp_path / "good.npy"), _steps())
