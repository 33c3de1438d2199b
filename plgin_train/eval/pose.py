"""KITTI odometry pose evaluation: absolute trajectory error (ATE) over overlapping 5-frame snippets.

Conventions. ``poses/NN.txt`` gives ``P_t``, the pose of camera 0 at frame ``t`` in the coordinates of camera 0
at frame 0 (it maps points of frame ``t`` into frame 0). The *relative pose* of step ``t`` is
``rel_t = inv(P_t) @ P_{t+1}``: the pose of frame ``t + 1`` in frame ``t``'s coordinates, i.e. the transform
mapping points of frame ``t + 1`` into frame ``t`` (``("T", 1, 0)`` in :mod:`plgin_train.schema` naming with
target ``t`` and source ``t + 1``; a network's ``("T", 0, 1)`` must be inverted first).

Chaining. Within a snippet the poses in the first frame's coordinates are ``Q_0 = I``,
``Q_{k+1} = Q_k @ rel_{i+k}`` (right-multiplication, since ``inv(P_i) P_{i+k+1} = inv(P_i) P_{i+k} rel_{i+k}``);
left-multiplying (the order questioned in monodepth2's issue #143 on its ``evaluate_pose.py``) gives other
positions as soon as rotations and translations do not commute.

ATE of one snippet (Zhou et al.): ``pred += gt[0] - pred[0]``; ``s = sum(gt * pred) / sum(pred^2)``;
``ATE = sqrt(sum ||s pred - gt||^2) / L`` with ``L`` the snippet length (RMSE / sqrt(L), the published
definition). Reported: mean and (population) std over the snippets starting at every frame.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from plgin_train.constants import SNIPPET_LENGTH
from plgin_train.data.calib import read_odometry_poses
from plgin_train.device import DEVICE_CHOICES, resolve_device
from plgin_train.errors import add_debug_flag, one_line_errors

#: Largest deviation accepted in a predicted pose: max |R^T R - I|, |det R - 1| and |last row - (0, 0, 0, 1)|.
#: float32 network output composed in float64 stays near 1e-6; a non-rigid matrix is off by O(1).
RIGID_TOLERANCE = 1e-3


def _sequence_name(sequence: str | int) -> str:
    try:
        return f"{int(sequence):02d}"
    except ValueError:
        raise ValueError(f"sequence must be a number such as 09, got {sequence!r}") from None


def load_gt_poses(data_path: str | Path, sequence: str | int) -> np.ndarray:
    """(N, 4, 4) ground-truth poses of ``<data_path>/poses/<NN>.txt``."""
    return read_odometry_poses(Path(data_path) / "poses" / f"{_sequence_name(sequence)}.txt")


def _check_transforms(name: str, transforms: np.ndarray) -> np.ndarray:
    transforms = np.asarray(transforms, dtype=np.float64)
    if transforms.ndim != 3 or transforms.shape[1:] != (4, 4):
        raise ValueError(f"{name} must be (N, 4, 4) transforms, got shape {transforms.shape}")
    if not np.all(np.isfinite(transforms)):
        raise ValueError(f"{name} contains NaN or inf")
    return transforms


def check_rigid(name: str, transforms: np.ndarray, tolerance: float = RIGID_TOLERANCE) -> None:
    """Reject (..., 4, 4) matrices that are not rigid motions (orthonormal R with det +1, last row 0 0 0 1).

    Raises:
        ValueError: naming the first offending matrix by index and what is wrong with it.
    """
    rotations = transforms[..., :3, :3]
    orthonormality = np.abs(np.swapaxes(rotations, -1, -2) @ rotations - np.eye(3)).max(axis=(-1, -2))
    determinant = np.linalg.det(rotations)
    last_row = np.abs(transforms[..., 3, :] - (0.0, 0.0, 0.0, 1.0)).max(axis=-1)
    checks = (  # (deviation, value shown, message)
        (orthonormality, orthonormality, "its rotation part is not orthonormal (max |R^T R - I| = {:.3g})"),
        (np.abs(determinant - 1), determinant, "its rotation part has determinant {:.3g}, not +1"),
        (last_row, last_row, "its last row is not 0 0 0 1 (max deviation {:.3g})"),
    )
    for deviation, value, text in checks:
        bad = np.argwhere(deviation > tolerance)
        if len(bad):
            index = tuple(int(i) for i in bad[0])
            where = ", ".join(map(str, index))
            raise ValueError(f"{name}[{where}] is not a rigid motion: " + text.format(value[index]))


def load_predicted_poses(path: str | Path) -> np.ndarray:
    """Read ``--pred_poses``: an ``.npy`` of (N - 1, 4, 4) relative poses or (S, L, 4, 4) snippets.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: not a readable ``.npy`` (an ``.npz``, text, pickled data), not numbers, or another shape;
            the message says what was expected and what was found.
    """
    path = Path(path)
    expected = "an .npy of (N-1, 4, 4) relative poses inv(P_t) @ P_t+1 (or (S, L, 4, 4) snippet poses)"
    if not path.is_file():
        raise FileNotFoundError(f"--pred_poses file not found: {path}")
    try:
        loaded = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:
        raise ValueError(f"--pred_poses {path}: expected {expected}; cannot read it as .npy ({error})") from None
    if isinstance(loaded, np.lib.npyio.NpzFile):
        with loaded:
            keys = ", ".join(loaded.files[:5]) or "none"
        raise ValueError(f"--pred_poses {path}: expected {expected}, found an .npz archive (keys: {keys})")
    if not np.issubdtype(loaded.dtype, np.number) or np.issubdtype(loaded.dtype, np.complexfloating):
        raise ValueError(f"--pred_poses {path}: expected {expected}, found {loaded.dtype} values")
    if not (loaded.ndim in (3, 4) and loaded.shape[-2:] == (4, 4)):
        raise ValueError(f"--pred_poses {path}: expected {expected}, found shape {loaded.shape}")
    return loaded.astype(np.float64)


def relative_poses(poses: np.ndarray) -> np.ndarray:
    """(N, 4, 4) absolute poses -> (N - 1, 4, 4) ``inv(P_t) @ P_{t+1}`` (frame t+1 in frame t's coordinates)."""
    poses = _check_transforms("poses", poses)
    return np.linalg.inv(poses[:-1]) @ poses[1:]


def snippet_positions(relatives: np.ndarray) -> np.ndarray:
    """Positions of a snippet's frames in its first frame's coordinates by right-multiplying the steps.

    Args:
        relatives: (L - 1, 4, 4) relative poses ``rel_k`` (frame k+1 in frame k), e.g. (4, 4, 4) for L = 5.

    Returns:
        (L, 3): ``Q_0 = I``, ``Q_{k+1} = Q_k @ rel_k``; row k is the translation of ``Q_k``.
    """
    relatives = _check_transforms("relatives", relatives)
    pose = np.eye(4)
    positions = [pose[:3, 3].copy()]
    for relative in relatives:
        pose = pose @ relative
        positions.append(pose[:3, 3].copy())
    return np.stack(positions)


def compute_ate(gt_xyz: np.ndarray, pred_xyz: np.ndarray) -> float:
    """ATE of one snippet after aligning the first position and the least-squares scale (module docstring).

    Args:
        gt_xyz: (L, 3) ground-truth positions.
        pred_xyz: (L, 3) predicted positions.

    A prediction of no motion at all leaves the scale undefined; every scale then gives the same error
    ``sqrt(sum ||gt - gt[0]||^2) / L``, which is returned.
    """
    gt_xyz = np.asarray(gt_xyz, dtype=np.float64)
    pred_xyz = np.asarray(pred_xyz, dtype=np.float64)
    if gt_xyz.ndim != 2 or gt_xyz.shape[1] != 3 or gt_xyz.shape != pred_xyz.shape:
        raise ValueError(f"gt_xyz and pred_xyz must both be (L, 3), got {gt_xyz.shape} and {pred_xyz.shape}")
    pred_xyz = pred_xyz + (gt_xyz[0] - pred_xyz[0])
    norm = np.sum(pred_xyz**2)
    scale = np.sum(gt_xyz * pred_xyz) / norm if norm > 0 else 1.0
    return float(np.sqrt(np.sum((scale * pred_xyz - gt_xyz) ** 2)) / len(gt_xyz))


def evaluate_pose(
    gt_poses: np.ndarray, pred_relatives: np.ndarray, snippet_length: int = SNIPPET_LENGTH
) -> dict[str, float]:
    """ATE over every snippet of ``snippet_length`` frames (overlapping, one starting at each frame).

    Args:
        gt_poses: (N, 4, 4) absolute ground-truth poses.
        pred_relatives: (N - 1, 4, 4) predicted relative poses in the ``inv(P_t) @ P_{t+1}`` convention.
        snippet_length: frames per snippet.

    Returns:
        ``ate_mean``, ``ate_std`` and ``n_snippets`` (= N - snippet_length + 1).
    """
    gt_poses = _check_transforms("gt_poses", gt_poses)
    pred_relatives = _check_transforms("pred_relatives", pred_relatives)
    check_rigid("pred_relatives", pred_relatives)
    if snippet_length < 2:
        raise ValueError(f"snippet_length must be at least 2, got {snippet_length}")
    if len(pred_relatives) != len(gt_poses) - 1:
        raise ValueError(
            f"{len(pred_relatives)} predicted relative poses for {len(gt_poses)} ground-truth frames: "
            f"expected {len(gt_poses) - 1} (one per consecutive pair)"
        )
    if len(gt_poses) < snippet_length:
        raise ValueError(f"{len(gt_poses)} frames are fewer than one snippet of {snippet_length}")
    gt_relatives = relative_poses(gt_poses)
    steps = snippet_length - 1
    errors = np.array(
        [
            compute_ate(
                snippet_positions(gt_relatives[start : start + steps]),
                snippet_positions(pred_relatives[start : start + steps]),
            )
            for start in range(len(gt_poses) - snippet_length + 1)
        ]
    )
    return {"ate_mean": float(errors.mean()), "ate_std": float(errors.std()), "n_snippets": int(len(errors))}


def build_parser() -> argparse.ArgumentParser:
    """Arguments of ``scripts/evaluate_pose.py``."""
    parser = argparse.ArgumentParser(description="Evaluate ego-motion on a KITTI odometry sequence (5-frame ATE).")
    parser.add_argument("--data_path", type=Path, required=True, help="KITTI odometry root (poses/, sequences/)")
    parser.add_argument("--sequence", default="09", help="sequence number, e.g. 09 or 10")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", help="run folder or checkpoint file to predict with")
    source.add_argument("--pred_poses", type=Path, help=".npy (N-1, 4, 4) relative poses inv(P_t) @ P_t+1")
    parser.add_argument("--json", type=Path, help="write the result to this JSON file")
    parser.add_argument("--device", default="auto", help=DEVICE_CHOICES)
    add_debug_flag(parser)
    return parser


def evaluate_pose_snippets(gt_poses: np.ndarray, snippet_poses: np.ndarray) -> dict[str, float]:
    """ATE of predicted snippets, each against the ground truth of the same frames.

    Snippet ``i`` covers frames ``i .. i + L - 1`` (one starting at every frame); its ground-truth positions
    are the translations of ``inv(P_i) @ P_{i+k}`` and its predicted ones those of ``snippet_poses[i, k]``;
    :func:`compute_ate` aligns and scores each. For snippets chained from relative
    poses this equals :func:`evaluate_pose`.

    Args:
        gt_poses: (N, 4, 4) absolute poses (``poses/NN.txt``).
        snippet_poses: (N - L + 1, L, 4, 4) poses in each snippet's first frame
            (:func:`plgin_train.eval.predict.predict_snippet_poses`).

    Returns:
        ``ate_mean``, ``ate_std`` (population std over snippets) and ``n_snippets``.
    """
    gt_poses = np.asarray(gt_poses, dtype=np.float64)
    snippet_poses = np.asarray(snippet_poses, dtype=np.float64)
    if snippet_poses.ndim != 4 or snippet_poses.shape[2:] != (4, 4):
        raise ValueError(f"snippet_poses must be (S, L, 4, 4), got shape {snippet_poses.shape}")
    if not np.all(np.isfinite(snippet_poses)):
        raise ValueError("snippet_poses contains NaN or inf")
    check_rigid("snippet_poses", snippet_poses)
    count, length = snippet_poses.shape[:2]
    if count != len(gt_poses) - length + 1:
        raise ValueError(
            f"{count} snippets of {length} frames for {len(gt_poses)} ground-truth frames: "
            f"expected {len(gt_poses) - length + 1} (one starting at every frame)"
        )
    steps = relative_poses(gt_poses)
    errors = []
    for start in range(count):
        gt = [np.eye(4)]
        for step in steps[start : start + length - 1]:
            gt.append(gt[-1] @ step)
        errors.append(compute_ate(np.stack(gt)[:, :3, 3], snippet_poses[start, :, :3, 3]))
    return {"ate_mean": float(np.mean(errors)), "ate_std": float(np.std(errors)), "n_snippets": int(count)}


def run_pose_evaluation(args: argparse.Namespace) -> dict:
    """Load GT, obtain the relative poses, evaluate; returns the JSON payload."""
    gt_poses = load_gt_poses(args.data_path, args.sequence)
    if args.checkpoint is not None:
        # Snippets: a 5-frame network (Zhou et al.) predicts each snippet directly; pairwise networks are
        # chained inside the predictor, which then scores exactly like evaluate_pose on relative poses.
        from plgin_train.eval.predict import predict_snippet_poses  # the model code, only for --checkpoint

        device = resolve_device(args.device, option="--device")
        pred = predict_snippet_poses(args.checkpoint, str(args.data_path), args.sequence, device)
    else:
        pred = load_predicted_poses(args.pred_poses)
    metrics = evaluate_pose_snippets(gt_poses, pred) if np.ndim(pred) == 4 else evaluate_pose(gt_poses, pred)
    return {
        "metrics": metrics,
        "sequence": _sequence_name(args.sequence),
        "prediction": str(args.checkpoint if args.checkpoint is not None else args.pred_poses),
    }


def main(argv: Sequence[str] | None = None) -> dict:
    """``scripts/evaluate_pose.py``: print ATE mean and std, optionally write JSON; returns the JSON payload.

    Input errors exit with one line (``plgin_train.errors``) instead of a traceback.
    """
    args = build_parser().parse_args(argv)
    with one_line_errors(args.debug):
        result = run_pose_evaluation(args)
    metrics = result["metrics"]
    print(
        f"sequence {result['sequence']}: ATE {metrics['ate_mean']:.4f} +- {metrics['ate_std']:.4f} m "
        f"over {metrics['n_snippets']} snippets of {SNIPPET_LENGTH} frames"
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return result
