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
    unreadable = sum(
        f == other and any(s == c and abs(t - x) <= 1 for x, c in ((u, other_side), (v, last_side)))
        for f, t, s in train
    )
    assert unreadable >= 2  # lines u and v, at least
    assert counts(full, "train_files.txt")["unreadable image"] == unreadable

    assert main(["--data_path", str(tree), "--split", str(tree / "splits"), "--png", "--full"]) == 1
    out = capsys.readouterr().out
    assert f"missing neighbour frames: line 1 '{folder} {t:010d} {side}': {image(tree, folder, t + 1, side)}" in out
    assert f"cannot read image {image(tree, other, u, other_side)}" in out
    assert f"cannot read image {image(tree, other, v, last_side)}" in out


def test_missing_calibration_and_velodyne(tree):
    """Without 2011_09_26's calib_cam_to_cam.txt every line of that date fails (and no line of the other date);
    a removed test scan is one test line."""
    test = lines_of(tree, "test")
    folder, frame, _ = test[3]
    (tree / folder / "velodyne_points" / "data" / f"{frame:010d}.bin").unlink()
    report = check_data(tree, str(tree / "splits"), png=True)
    assert counts(report, "test_files.txt") == {"lines": len(test), "ok": len(test) - 1, "missing Velodyne scan": 1}

    (tree / DATE / "calib_cam_to_cam.txt").unlink()
    report = check_data(tree, str(tree / "splits"), png=True)
    for split in report.splits:
        on_date = sum(folder.startswith(DATE) for folder, _, _ in lines_of(tree, split.name.split("_")[0]))
        assert 0 < on_date < split.lines
        assert split.counts()["missing or bad calibration"] == on_date and split.bad_lines == on_date
    assert "calibration file not found" in report.splits[0].problems["missing or bad calibration"][0]


def test_training_stops_with_the_summary(tree):
    """The trainer's start-up check raises the report before building anything."""
    from plgin_train.trainer import Trainer

    folder, t, side = lines_of(tree, "train")[0]
    image(tree, folder, t - 1, side).unlink()
    cfg = load_config(
        None,
        [
            f"data.path={tree}",
            f"data.split={tree / 'splits'}",
            "data.png=true",
            "data.height=64",
            "data.width=192",
            "train.device=cpu",
        ],
    )
    with pytest.raises(DataCheckError, match=r"(?s)train_files.txt: \d+ lines, \d+ OK, \d+ with missing neighbour"):
        Trainer(cfg, progress=False)


def _calib(tree: Path) -> Path:
    return tree / DATE / "calib_cam_to_cam.txt"


def _set_key(path: Path, key: str, value: str) -> None:
    path.write_text(
        "".join(
            f"{key}: {value}\n" if line.startswith(f"{key}:") else line
            for line in path.read_text().splitlines(keepends=True)
        )
    )


#: Damage done to a copy of the tree, and what the report must name (a file and the reason).
DAMAGE = {
    "missing image": (
        lambda tree, line: image(tree, line[0], line[1], line[2]).unlink(),
        lambda tree, line: (
            f"missing target image: line 1 '{line[0]} {line[1]:010d} {line[2]}': "
            f"{image(tree, line[0], line[1], line[2])}"
        ),
    ),
    "missing neighbour": (
        lambda tree, line: image(tree, line[0], line[1] + 1, line[2]).unlink(),
        lambda tree, line: (
            f"missing neighbour frames: line 1 '{line[0]} {line[1]:010d} {line[2]}': "
            f"{image(tree, line[0], line[1] + 1, line[2])}"
        ),
    ),
    "missing calibration": (
        lambda tree, line: _calib(tree).unlink(),
        lambda tree, line: f"calibration file not found: {_calib(tree)}",
    ),
    "garbled calibration": (
        lambda tree, line: _calib(tree).write_bytes(b"\x00\xff garbage\nP_rect_02: 1 2\n"),
        lambda tree, line: f"{_calib(tree)}",
    ),
    "NaN calibration": (
        lambda tree, line: _set_key(_calib(tree), "P_rect_02", "nan 0 1 0 0 1 0 0 0 0 1 0"),
        lambda tree, line: f"{_calib(tree)}: key 'P_rect_02' holds non-finite values",
    ),
    "singular calibration": (
        lambda tree, line: _set_key(_calib(tree), "P_rect_02", " ".join(["0"] * 12)),
        lambda tree, line: f"{_calib(tree)}: key 'P_rect_02': not a camera matrix",
    ),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_training_run_stops_with_the_whole_report(tree, damage, capsys):
    """Each class of bad input that stopped a run with only the report's header line: the run exits 1 and
    stderr holds the report's body naming the file (and the split line where there is one), no traceback."""
    from plgin_train.cli import main as cli_main

    lines = lines_of(tree, "train")
    line = next(x for x in lines if x[0].startswith(DATE) and x[2] == "l")
    # put that line first so that its examples are listed (the report shows the first few per problem)
    train_file = tree / "splits" / "train_files.txt"
    text = [x for x in train_file.read_text().splitlines() if x]
    chosen = f"{line[0]} {line[1]:010d} {line[2]}"
    train_file.write_text("\n".join([chosen, *[x for x in text if x != chosen]]) + "\n")
    do, expected = DAMAGE[damage]
    do(tree, line)
    status = cli_main(
        [
            "--config",
            "quickstart",
            f"data.path={tree}",
            f"data.split={tree / 'splits'}",
            f"eval.split={tree / 'splits'}",
            "data.synthetic.kind=",
            "train.max_steps=1",
            f"output.dir={tree / 'run'}",
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert status == 1
    assert err.startswith("error: data check of ") and "Traceback" not in err
    assert expected(tree, line) in err, err
    assert err.rstrip().endswith("problems found (a run would fail)")
    assert len(err.splitlines()) < 40  # bounded: the first few per problem and a count


def test_test_lines_need_only_their_target(tree):
    """The Eigen test split has frame-0 lines (no frame -1 exists): a test line needs only its own frame, so a
    frame-0 test line is OK while the same line in val lacks its neighbour."""
    folder, _, side = lines_of(tree, "test")[0]
    for mode in ("test", "val"):
        path = tree / "splits" / f"{mode}_files.txt"
        path.write_text(path.read_text() + f"{folder} {0:010d} {side}\n")
    report = check_data(tree, str(tree / "splits"), png=True)
    test_lines, val_lines = len(lines_of(tree, "test")), len(lines_of(tree, "val"))
    assert counts(report, "test_files.txt") == {"lines": test_lines, "ok": test_lines}
    assert counts(report, "val_files.txt") == {"lines": val_lines, "ok": val_lines - 1, "missing neighbour frames": 1}


def test_png_dataset_without_png_gets_a_hint(tree, capsys):
    """Every .jpg is missing, but the .png files are there: the report says which flag reads them."""
    assert main(["--data_path", str(tree), "--split", str(tree / "splits")]) == 1
    out = capsys.readouterr().out
    assert "hint: the missing .jpg images exist as .png files: use --png (data.png=true)" in out
    assert out.count("hint:") == 1
