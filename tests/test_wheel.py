"""The wheel works without the repository: build it offline, install it with --no-deps into a temporary target,
and from a folder outside the checkout run ``--print-config`` with a bare config name, the packaged splits,
and a two-step training on the synthetic tree through the ``plgin-train`` console command."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("plgin_train", "configs", "splits", "pyproject.toml", "setup.py", "MANIFEST.in", "README.md")


def run(args: list[str], cwd: Path, env: dict[str, str], timeout: float = 300) -> str:
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{' '.join(args)} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    """(target folder, environment whose only path to plgin_train is the installed wheel)."""
    work = tmp_path_factory.mktemp("wheel")
    source = work / "src"  # a copy, so the build writes no build/ or .egg-info into the checkout
    source.mkdir()
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.npz"))
        else:
            shutil.copy2(REPO / name, source / name)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PIP_NO_INDEX"] = "1"  # offline
    run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(work / "dist"),
            str(source),
        ],
        work,
        env,
    )
    wheels = list((work / "dist").glob("plgin_train-*.whl"))
    assert len(wheels) == 1
    target = work / "target"
    run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheels[0])], work, env)
    env["PYTHONPATH"] = str(target)
    return target, env


def test_packaged_configs_and_splits(installed, tmp_path):
    """A bare config name and the split names resolve inside the installed package, not the checkout."""
    target, env = installed
    out = run(
        [
            sys.executable,
            "-c",
            (
                "import plgin_train, plgin_train.resources as r; from plgin_train.data.splits import split_file; "
                "print(plgin_train.__file__); print(r.CONFIGS_DIR); print(split_file('eigen_zhou', 'train'))"
            ),
        ],
        tmp_path,
        env,
    )
    module, configs, split = out.splitlines()
    package = target / "plgin_train"
    assert Path(module).parent == package
    assert Path(configs) == package / "_resources" / "configs"
    assert Path(split) == package / "_resources" / "splits" / "eigen_zhou" / "train_files.txt"
    assert len(Path(split).read_text().split("\n")) - 1 == 39810  # the full Eigen-Zhou train split
    printed = run([sys.executable, "-m", "plgin_train", "--config", "monodepth2_wcl", "--print-config"], tmp_path, env)
    assert "name: wcl" in printed and "split: eigen_zhou" in printed
    ablation = run(
        [str(target / "bin" / "plgin-train"), "--config", "ablation/wcl_lambda0.1", "--print-config"], tmp_path, env
    )
    assert "weight: 0.1" in ablation
    tools = run(
        [
            str(target / "bin" / "plgin-train"),
            "download",
            "kitti_raw",
            "--out",
            str(tmp_path / "k"),
            "--split",
            "eigen",
            "--base_url",
            "http://127.0.0.1:9/",
            "--dry-run",
        ],
        tmp_path,
        env,
    )
    assert tools.startswith("eigen: 33 archives (28 drives + 5 calibration), size unknown")


def test_two_step_training_outside_the_repository(installed, synthetic_raw_root, tmp_path):
    """``plgin-train --config quickstart`` on the synthetic tree, 2 steps at 64x192, from a temporary folder."""
    target, env = installed
    run_dir = tmp_path / "run"
    out = run(
        [
            str(target / "bin" / "plgin-train"),
            "--config",
            "quickstart",
            "--no-progress",
            f"data.path={synthetic_raw_root}",
            f"data.split={synthetic_raw_root / 'splits'}",
            "data.synthetic.kind=",
            "data.height=64",
            "data.width=192",
            "train.max_steps=2",
            "train.batch_size=2",
            "train.num_workers=0",
            "val.max_batches=1",
            "eval.after_training=false",
            "output.tensorboard=false",
            "train.device=cpu",
            f"output.dir={run_dir}",
        ],
        tmp_path,
        env,
        timeout=400,
    )
    assert (run_dir / "config.yaml").is_file()
    assert list((run_dir / "checkpoints").glob("step_00000002.pt")), out
