"""``scripts/bench_train.py --against REV``: both trees are timed in their own processes and a ratio is printed.

The run is tiny (64x192 synthetic data, one step per timing): what is checked is the mechanism, not a speed.
Against ``HEAD`` the other tree is this repository's last commit, so both trees must run and give one row with
one timing each (``--rounds 1``); the printed speed-up must be the ratio of the two printed medians.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "scripts" / "bench_train.py"


def _run(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=600
    )


@pytest.mark.skipif(not (REPO / ".git").exists(), reason="--against needs a git checkout of the project")
def test_against_head_times_both_trees_and_prints_their_ratio(tmp_path: Path) -> None:
    done = _run(
        "--configs",
        "quickstart",
        "--against",
        "HEAD",
        "--rounds",
        "1",
        "--steps",
        "1",
        "--warmup",
        "0",
        "--batch_size",
        "2",
        "--threads",
        "1",
        "--data",
        str(tmp_path / "data"),
        "--synthetic",
        "64x192x6",
        "--no_loader",
        "--overrides",
        "data.height=64",
        "data.width=192",
        "eval.after_training=false",
    )
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [line for line in done.stdout.splitlines() if line.startswith("| quickstart |")]
    assert len(rows) == 1, done.stdout
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    mine, theirs, ratio = float(cells[1]), float(cells[2]), float(cells[3].rstrip("x"))
    assert mine > 0 and theirs > 0
    assert ratio == pytest.approx(theirs / mine, abs=0.006)  # printed with 2 decimals from the 3-decimal medians
    this_rounds, their_rounds = cells[4].split(";")
    assert float(this_rounds) == mine and float(their_rounds) == theirs  # one round: the median is that timing
    # the temporary worktree is removed again
    listed = subprocess.run(["git", "-C", str(REPO), "worktree", "list"], capture_output=True, text=True).stdout
    assert "bench_against_" not in listed


def test_against_an_unknown_revision_is_a_one_line_error(tmp_path: Path) -> None:
    done = _run(
        "--configs",
        "quickstart",
        "--against",
        "no-such-revision-xyz",
        "--data",
        str(tmp_path / "data"),
        "--synthetic",
        "64x192x6",
    )
    assert done.returncode != 0
    assert re.search(r"--against no-such-revision-xyz: cannot check it out", done.stderr)
    assert "Traceback" not in done.stderr


@pytest.mark.skipif(not (REPO / ".git").exists(), reason="--against needs a git checkout of the project")
def test_loader_table_against_head_has_both_trees_and_their_ratio(synthetic_raw_root: Path, tmp_path: Path) -> None:
    """``--loader_only --against HEAD`` at a tiny size (a copy of the session's 64x192 tree as the "full-size"
    data): for both image sources (JPEG, prepared cache) one row per tree with a worker's ms per item and the
    items/s of each worker count, and a reduction row that is the ratio of the two trees' costs."""
    shutil.copytree(synthetic_raw_root, tmp_path / "loader")
    done = _run(
        "--loader_only",
        "--against",
        "HEAD",
        "--rounds",
        "1",
        "--batch_size",
        "2",
        "--loader_items",
        "3",
        "--loader_batches",
        "1",
        "--loader_workers",
        "0",
        "1",
        "--loader_size",
        "96x32",
        "--loader_data",
        str(tmp_path / "loader"),
        "--synthetic",
        "64x192x6",
        "--data",
        str(tmp_path / "data"),
    )
    assert done.returncode == 0, done.stderr[-2000:]
    table = [line for line in done.stdout.splitlines() if line.startswith("| JPEG") or line.startswith("| prepared")]
    assert len(table) == 6, done.stdout  # 2 sources x 2 trees in the loader table, 2 reduction rows
    costs = {}
    for line in table[:4]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert float(cells[2]) > 0 and float(cells[3]) > 0 and float(cells[4]) > 0
        costs[(cells[0], cells[1])] = float(cells[2])
    for line in table[4:]:
        source, mine, theirs, ratio = [c.strip() for c in line.strip("|").split("|")]
        assert float(mine) == costs[(source, "this")] and float(theirs) == costs[(source, "HEAD")]
        assert float(ratio.rstrip("x")) == pytest.approx(float(theirs) / float(mine), abs=0.03)
