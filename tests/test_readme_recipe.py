"""The README's "From zero to a KITTI run" block, run as written, in order.

The commands are read from the README itself, so the README and this test cannot drift apart. They run on a
tiny synthetic twin of KITTI: raw drives on two dates of two image sizes, named like real KITTI drives (those
the Eigen splits and the archive list name), zipped like KITTI's archives and served from a loopback HTTP
server, plus an odometry tree holding sequence 09. What is substituted, and nothing else: the dataset paths,
the training size (``640x192`` and the train/reproduce overrides), the run's length, ``--base_url`` (the
server standing in for KITTI's), and the split names ``eigen_zhou`` / ``eigen``, which resolve to folders of
the twin's split files in the working directory (a folder there wins over a packaged split name).
ImageNet weights come from the session's temporary torchvision cache (``conftest.imagenet_cache``).
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest

from plgin_train.cli import main as cli_main
from plgin_train.data.synthetic import generate_odom, generate_raw
from tests.data.test_download import Server, files_under, zip_tree

REPO = Path(__file__).resolve().parents[1]
#: The twin's drives (generator order: dates alternate) renamed to real KITTI drives of the same dates: the
#: first two train / validate (eigen_zhou names both), the last two are the test drives (eigen names both).
DRIVE_NAMES = {
    "2011_09_26/2011_09_26_drive_0001_sync": "2011_09_26/2011_09_26_drive_0001_sync",
    "2011_09_28/2011_09_28_drive_0002_sync": "2011_09_28/2011_09_28_drive_0001_sync",
    "2011_09_26/2011_09_26_drive_0003_sync": "2011_09_26/2011_09_26_drive_0002_sync",
    "2011_09_28/2011_09_28_drive_0004_sync": "2011_09_28/2011_09_28_drive_0002_sync",
}
#: Overrides that make a training run tiny (the size and length; the rest is the config's).
TINY_RUN = [
    "data.height=64",
    "data.width=192",
    "train.batch_size=2",
    "train.max_steps=2",
    "train.num_workers=0",
    "val.max_batches=1",
    "train.device=cpu",
    "output.image_every=0",
    "eval.batch_size=4",
]


def readme_recipe() -> list[str]:
    """The command lines of the first bash block of the README section "From zero to a KITTI run"."""
    text = (REPO / "README.md").read_text()
    section = text.split("## From zero to a KITTI run", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block, "the README section has no bash block"
    return [line.strip() for line in block.group(1).splitlines() if line.strip() and not line.lstrip().startswith("#")]


def build_twin(root: Path) -> tuple[Path, Path, dict[str, bytes]]:
    """The raw and odometry twins under ``root`` and the archives serving them (URL path -> zip bytes)."""
    raw = generate_raw(
        root / "gen_raw",
        height=64,
        width=192,
        n_drives=4,
        n_frames=9,
        n_dates=2,
        n_test_drives=2,
        seed=3,
        workers=2,
        progress=False,
    )
    for old, new in DRIVE_NAMES.items():
        if old != new:
            (raw / old).rename(raw / new)
    for split in (raw / "splits").glob("*_files.txt"):
        text = split.read_text()
        for old, new in DRIVE_NAMES.items():
            text = text.replace(old + " ", new + " ")
        split.write_text(text)
    files: dict[str, bytes] = {}
    for date_dir in sorted(p for p in raw.iterdir() if p.name.startswith("2011_")):
        files[f"raw_data/{date_dir.name}_calib.zip"] = zip_tree(raw, sorted(date_dir.glob("calib_*.txt")))
        for drive_dir in sorted(date_dir.glob("*_sync")):
            drive = drive_dir.name.removesuffix("_sync")
            files[f"raw_data/{drive}/{drive_dir.name}.zip"] = zip_tree(raw, files_under(drive_dir))
    odom = generate_odom(
        root / "gen_odom", height=64, width=192, n_sequences=2, n_frames=8, seed=4, workers=2, progress=False
    )
    (odom / "sequences" / "01").rename(odom / "sequences" / "09")
    (odom / "poses" / "01.txt").rename(odom / "poses" / "09.txt")
    sequences = odom / "sequences"
    files["data_odometry_color.zip"] = zip_tree(
        odom, [p for p in files_under(sequences) if p.name != "calib.txt"], "dataset/"
    )
    files["data_odometry_calib.zip"] = zip_tree(odom, sorted(sequences.glob("*/calib.txt")), "dataset/")
    files["data_odometry_poses.zip"] = zip_tree(odom, files_under(odom / "poses"), "dataset/")
    return raw, odom, files


def substitute(command: str, raw: Path, odom: Path, url: str) -> list[str]:
    """The README's command with the twin's paths, sizes and run length (module docstring)."""
    argv = shlex.split(
        command.replace("/data/kitti_raw", str(raw)).replace("/data/kitti_odom", str(odom)).replace("640x192", "192x64")
    )
    assert argv[0] == "plgin-train", command
    argv = argv[1:]
    if argv[0] == "download":
        argv += ["--base_url", url, "--no-progress"]
    elif argv[0] == "--config":
        argv += ["--no-progress", *TINY_RUN]
    elif argv[0] == "reproduce":
        argv += ["--steps", "2", "--no_progress", "--device", "cpu", *TINY_RUN]
    return argv


def run(argv: list[str]) -> int:
    try:
        status = cli_main(argv)
    except SystemExit as stop:
        status = stop.code
    return 0 if status is None else status


def test_the_readme_recipe_runs_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    twin_raw, _, files = build_twin(tmp_path / "twin")
    work = tmp_path / "work"
    (work / "eigen_zhou").mkdir(parents=True)
    (work / "eigen").mkdir()
    for name in ("train_files.txt", "val_files.txt"):
        shutil.copy(twin_raw / "splits" / name, work / "eigen_zhou" / name)
    shutil.copy(twin_raw / "splits" / "test_files.txt", work / "eigen" / "test_files.txt")
    test_dates = {line.split("/")[0] for line in (work / "eigen" / "test_files.txt").read_text().split()[::3]}
    assert test_dates == {"2011_09_26", "2011_09_28"}  # the test split mixes two image sizes
    n_test = len((work / "eigen" / "test_files.txt").read_text().split("\n")) - 1
    monkeypatch.chdir(work)
    raw, odom = tmp_path / "kitti_raw", tmp_path / "kitti_odom"
    commands = readme_recipe()
    tools = [substitute(c, raw, odom, "http://unused/")[0] for c in commands]
    assert tools == [
        "download",
        "download",
        "prepare",
        "prepare",
        "check",
        "check",
        "--config",
        "export_gt_depth",
        "evaluate_depth",
        "evaluate_pose",
        "reproduce",
    ], tools
    with Server(files) as server:
        for command in commands:
            argv = substitute(command, raw, odom, server.url)
            status = run(argv)
            out, err = capsys.readouterr()
            assert status == 0, f"{command}\n-> exit {status}\n{out[-3000:]}\n{err[-3000:]}"
            if argv[0] == "evaluate_depth":  # every test line of both dates scored
                assert "abs_rel" in out and f"\n{n_test} images" in out, out
    # what each step left behind
    assert (raw / "2011_09_28" / "calib_cam_to_cam.txt").is_file() and (odom / "poses" / "09.txt").is_file()
    assert sorted(p.name for p in (raw / "resized").iterdir()) == ["192x64"]
    metrics = json.loads((work / "runs" / "monodepth2_wcl" / "metrics.json").read_text())
    assert metrics["step"] == 2 and np.isfinite(metrics["test"]["abs_rel"]), metrics
    assert np.isfinite(metrics["val"]["depth/abs_rel"]), metrics
    assert metrics["test"]["n_images"] == n_test
    assert (work / "eigen" / "gt_depths.npz").is_file()
    assert (work / "reproduction" / "results.md").is_file()
