"""Every user-facing entry point answers an anticipated bad input with one line naming the file, line or key,
a non-zero exit status and no traceback; ``--debug`` shows the traceback.

Each case is a real subprocess (the way a user runs it). They are started together on first use and awaited
per test, so the interpreter start-ups overlap.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "scripts"
TIMEOUT_S = 600


def _inputs(root: Path) -> dict[str, list[str]]:
    """Write the bad inputs under ``root``; returns each case's command line."""
    split = root / "split"
    split.mkdir()
    (split / "test_files.txt").write_text(
        "2011_09_26/2011_09_26_drive_0001_sync 1 l\n2011_09_26/2011_09_26_drive_0001_sync x l\n"
    )
    good_split = root / "good_split"
    good_split.mkdir()
    (good_split / "test_files.txt").write_text("2011_09_26/2011_09_26_drive_0001_sync 1 l\n")
    np.savez_compressed(root / "gt.npz", **{"000000": np.ones((4, 8), np.float32)})
    (root / "truncated.npz").write_bytes((root / "gt.npz").read_bytes()[:40])
    np.save(root / "disps.npy", np.ones((1, 4, 8), np.float32))
    (root / "odom" / "poses").mkdir(parents=True)
    (root / "odom" / "poses" / "09.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 6)
    np.savez(root / "poses.npz", poses=np.tile(np.eye(4), (5, 1, 1)))
    torch.save({"model": {}, "config": {}, "rng": {"numpy": np.random.get_state()}}, root / "old.pt")
    (root / "images").mkdir()
    Image.new("RGB", (16, 8)).save(root / "images" / "street.png")
    (root / "out" / "monodepth2_416x128" / "checkpoints").mkdir(parents=True)
    (root / "out" / "monodepth2_416x128" / "checkpoints" / "step_00000001.pt").write_bytes(b"PK\x03\x04 cut short")
    (root / "bench_data").mkdir()
    (root / "bench_data" / "user_data.txt").write_text("a user-provided dataset: never generated over\n")
    (root / "a_file").write_text("")
    config = root / "tiny.yaml"
    config.write_text("train: {device: cpu}\n")
    python = sys.executable
    return {
        "train_batch_size": [python, "-m", "plgin_train", "--config", str(config), "train.batch_size=0"],
        "train_cuda": [python, "-m", "plgin_train", "--config", str(config), "train.device=cuda"],
        "train_debug": [python, "-m", "plgin_train", "--config", str(config), "--debug", "train.batch_size=0"],
        "evaluate_depth_truncated_gt": [
            python,
            str(SCRIPTS / "evaluate_depth.py"),
            "--split",
            str(good_split),
            "--pred_disps",
            str(root / "disps.npy"),
            "--gt",
            str(root / "truncated.npz"),
        ],
        "evaluate_depth_npy_gt": [
            python,
            str(SCRIPTS / "evaluate_depth.py"),
            "--split",
            str(good_split),
            "--pred_disps",
            str(root / "disps.npy"),
            "--gt",
            str(root / "disps.npy"),
        ],
        "evaluate_pose": [
            python,
            str(SCRIPTS / "evaluate_pose.py"),
            "--data_path",
            str(root / "odom"),
            "--sequence",
            "09",
            "--pred_poses",
            str(root / "poses.npz"),
        ],
        "predict": [
            python,
            str(SCRIPTS / "predict.py"),
            "--checkpoint",
            str(root / "old.pt"),
            "--input",
            str(root / "images"),
            "--out",
            str(root / "predictions"),
            "--device",
            "cpu",
        ],
        "export_gt_depth": [
            python,
            str(SCRIPTS / "export_gt_depth.py"),
            "--data_path",
            str(root),
            "--split",
            str(split),
        ],
        "reproduce": [
            python,
            str(SCRIPTS / "reproduce.py"),
            "--rows",
            "monodepth2_416x128",
            "--kitti_raw",
            str(root),
            "--steps",
            "1",
            "--out",
            str(root / "out"),
            "--device",
            "cpu",
        ],
        "bench_train": [
            python,
            str(SCRIPTS / "bench_train.py"),
            "--data",
            str(root / "bench_data"),
            "--configs",
            "no_such_config",
        ],
        "bench_wcl": [python, str(SCRIPTS / "bench_wcl.py"), "--device", "no_such_device"],
        "synthetic": [python, "-m", "plgin_train.data.synthetic", "raw", "--out", str(root / "a_file" / "data")],
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, subprocess.Popen]:
    root = tmp_path_factory.mktemp("entry_points")
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    started = {
        name: subprocess.Popen(command, cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name, command in _inputs(root).items()
    }
    yield started
    for process in started.values():
        if process.poll() is None:
            process.kill()


def finished(runs: dict[str, subprocess.Popen], name: str) -> tuple[int, str]:
    """Exit status and stderr of a case."""
    _, err = runs[name].communicate(timeout=TIMEOUT_S)
    return runs[name].returncode, err


# (case, exit status, the one line on stderr as a regex)
CASES = [
    ("train_batch_size", 2, r"config error: 'train\.batch_size': must be at least 1, got 0"),
    (
        "evaluate_depth_truncated_gt",
        1,
        r"error: .*truncated\.npz is not a readable ground-truth \.npz \(truncated or corrupt",
    ),
    ("evaluate_depth_npy_gt", 1, r"error: .*disps\.npy holds one array of shape \(1, 4, 8\), not a ground-truth \.npz"),
    (
        "evaluate_pose",
        1,
        r"error: --pred_poses .*poses\.npz: expected an \.npy of \(N-1, 4, 4\) relative poses "
        r".*found an \.npz archive \(keys: poses\)",
    ),
    ("predict", 1, r"error: .*old\.pt holds pickled Python objects \(numpy\..*\), so it is not opened"),
    ("export_gt_depth", 1, r"error: .*test_files\.txt line 2: '.* x l': the frame must be an integer, got 'x'"),
    ("reproduce", 1, r"error: .*step_00000001\.pt is not a plgin-train checkpoint: not a readable torch\.save file"),
    ("bench_train", 1, r"error: config file not found: .*no_such_config\.yaml"),
    ("synthetic", 1, r"error: .*Not a directory: .*a_file/data"),
]


@pytest.mark.parametrize(("name", "status", "message"), CASES, ids=[case[0] for case in CASES])
def test_bad_input_gets_one_line(runs, name: str, status: int, message: str) -> None:
    code, err = finished(runs, name)
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == status and len(lines) == 1, err
    assert re.match(message, lines[0]), lines[0]


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_without_a_gpu(runs) -> None:
    code, err = finished(runs, "train_cuda")
    assert code == 1 and "Traceback" not in err
    assert err.strip() == "error: 'train.device': 'cuda' but no CUDA device is available (use train.device=cpu)"


def test_argparse_rejects_a_bad_device(runs) -> None:
    """bench_wcl checks --device while parsing: argparse's usage line, then the error, status 2."""
    code, err = finished(runs, "bench_wcl")
    assert code == 2 and "Traceback" not in err
    assert (
        err.strip()
        .splitlines()[-1]
        .endswith("argument --device: not a device name: 'no_such_device' (cpu, cuda or cuda:N)")
    )


def test_debug_shows_the_traceback(runs) -> None:
    code, err = finished(runs, "train_debug")
    assert code == 1 and "Traceback (most recent call last)" in err
    assert "ConfigError: 'train.batch_size': must be at least 1, got 0" in err
