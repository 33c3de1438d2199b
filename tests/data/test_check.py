"""``plgin_train.data.check`` on copies of the synthetic raw tree with files removed or damaged.

Expected counts are derived from the split lines themselves: a line ``(drive, t, side)`` with frame ids
(0, -1, 1) reads frames t-1, t, t+1 of its drive and camera, so removing frame u of (drive, side) makes the
line ``(drive, u, side)`` lose its target and the lines ``(drive, u +- 1, side)`` lose a neighbour.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from plgin_train.config import load_config
from plgin_train.data.check import DataCheckError, check_data, main
from plgin_train.data.splits import parse_line

DATE = "2011_09_26"


@pytest.fixture()
def tree(synthetic_raw_root: Path, tmp_path: Path) -> Path:
    """A writable copy of the session's synthetic raw tree."""
    return Path(shutil.copytree(synthetic_raw_root, tmp_path / "raw", ignore=shutil.ignore_patterns("synthetic_gt")))


def lines_of(tree: Path, mode: str) -> list[tuple[str, int, str]]:
    return [parse_line(line) for line in (tree / "splits" / f"{mode}_files.txt").read_text().split("\n") if line]


def referencing(lines: list[tuple[str, int, str]], folder: str, frame: int, side: str, offsets: tuple[int, ...]) -> int:
    """Lines of (folder, side) whose frame + one of ``offsets`` is ``frame``."""
    return sum(f == folder and s == side and frame - t in offsets for f, t, s in lines)


def image(tree: Path, folder: str, frame: int, side: str) -> Path:
    return tree / folder / f"image_0{2 if side == 'l' else 3}" / "data" / f"{frame:010d}.png"


def counts(report, name: str) -> dict[str, int]:
    split = next(s for s in report.splits if s.name == name)
    return {"lines": split.lines, "ok": split.ok, **{k: v for k, v in split.counts().items() if v}}


def test_clean_tree_passes(tree, capsys):
    """Every line of the three split files is OK; exit status 0."""
    assert main(["--data_path", str(tree), "--split", str(tree / "splits"), "--png"]) == 0
    out = capsys.readouterr().out
    for mode in ("train", "val", "test"):
        n = len(lines_of(tree, mode))
        assert f"  {mode}_files.txt: {n} lines, {n} OK\n" in out
    assert out.rstrip().endswith("everything a run needs is there")


def test_missing_neighbour_and_truncated_png(tree, capsys):
    """Frame t+1 of the first train line is removed; the targets of the first and of the last train line of
    the other drive (frames u and v) are cut to half their bytes. Stat-only counts follow the derivation
    above; the sample decodes the first target of each drive and camera, so it finds u in exactly one line
    and misses v; --full finds every train line that reads u or v (target or neighbour)."""
    train, val = lines_of(tree, "train"), lines_of(tree, "val")
    folder, t, side = train[0]
    image(tree, folder, t + 1, side).unlink()
    other, u, other_side = next(line for line in train if line[0] != folder)
    _, v, last_side = [line for line in train if line[0] == other][-1]
    for frame, camera in ((u, other_side), (v, last_side)):
        damaged = image(tree, other, frame, camera)
        damaged.write_bytes(damaged.read_bytes()[: damaged.stat().st_size // 2])

    fast = check_data(tree, str(tree / "splits"), png=True)
    for mode, lines, name in (("train", train, "train_files.txt"), ("val", val, "val_files.txt")):
        target = referencing(lines, folder, t + 1, side, (0,))
        neighbour = referencing(lines, folder, t + 1, side, (-1, 1))
        expected = {"missing target image": target, "missing neighbour frames": neighbour}
        if mode == "train":
            expected["unreadable image"] = 1
        expected = {k: v for k, v in expected.items() if v}
        assert counts(fast, name) == {"lines": len(lines), "ok": len(lines) - sum(expected.values()), **expected}
    assert not fast.ok

    full = check_data(tree, str(tree / "splits"), png=True, full=True)
    unreadable = sum(f == other and any(s == c and abs(t - x) <= 1 for x, c in ((u, other_side), (v, last_side)))
                     for f, t, s in train)
    assert unreadable >= 2  # lines u and v, at least
    assert counts(full, "train_files.txt")["unreadable image"] == unreadable

    assert main(["--data_path", str(tree), "--split", str(tree / "splits"), "--png", "--full"]) == 1
    out = capsys.readouterr().out
    assert f"missing neighbour frames: line 1 '{folder} {t:010d} {side}': {image(tree, folder, t + 1, side)}" in out
    assert f"cannot read image {image(tree, other, u, other_side)}" in out
    assert f"cannot read image {image(tree, other, v, last_side)}" in out


def test_missing_calibration_and_velodyne(tree):
    """Without calib_cam_to_cam.txt every line of the single date fails; a removed test scan is one test line."""
    test = lines_of(tree, "test")
    folder, frame, _ = test[3]
    (tree / folder / "velodyne_points" / "data" / f"{frame:010d}.bin").unlink()
    report = check_data(tree, str(tree / "splits"), png=True)
    assert counts(report, "test_files.txt") == {"lines": len(test), "ok": len(test) - 1, "missing Velodyne scan": 1}

    (tree / DATE / "calib_cam_to_cam.txt").unlink()
    report = check_data(tree, str(tree / "splits"), png=True)
    for split in report.splits:
        assert split.counts()["missing calibration"] == split.lines and split.ok == 0
    assert "calibration file not found" in report.splits[0].problems["missing calibration"][0]


def test_training_stops_with_the_summary(tree):
    """The trainer's start-up check raises the report before building anything."""
    from plgin_train.trainer import Trainer

    folder, t, side = lines_of(tree, "train")[0]
    image(tree, folder, t - 1, side).unlink()
    cfg = load_config(None, [f"data.path={tree}", f"data.split={tree / 'splits'}", "data.png=true",
                             "data.height=64", "data.width=192", "train.device=cpu"])
    with pytest.raises(DataCheckError, match=r"(?s)train_files.txt: \d+ lines, \d+ OK, \d+ with missing neighbour"):
        Trainer(cfg, progress=False)
