"""``scripts/gpu_check.sh --dry``: every section of the GPU check runs on the CPU at a tiny size and prints its
table, so the script cannot rot before its first run on a GPU."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _rows(text: str, start: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith(start)]


def test_gpu_check_dry_mode_runs_every_section(tmp_path: Path) -> None:
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OUT": str(out), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        ["bash", str(REPO / "scripts" / "gpu_check.sh"), "--dry"],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=1200,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "failed" not in done.stdout

    wcl = (out / "bench_wcl.md").read_text()
    for backend in ("unrolled", "envelope"):
        (row,) = [r for r in _rows(wcl, "| 832 | 2 |") if r[2] == backend]
        assert float(row[4]) > 0  # fwd+bwd seconds
    assert "reference (float64)" in wcl  # present, or a row saying it is missing

    (step,) = _rows((out / "bench_train.md").read_text(), "| monodepth2 |")
    assert step[1] == "96x64" and step[2] == "eager, amp bf16" and float(step[3]) > 0

    loader = (out / "bench_loader.md").read_text()
    sources = {r[0]: r for r in _rows(loader, "| JPEG") + _rows(loader, "| prepared")}
    assert set(sources) == {"JPEG (full size)", "prepared cache"}
    for row in sources.values():
        assert row[1] == "this" and float(row[2]) > 0 and float(row[3]) > 0 and float(row[4]) > 0

    runs = {r[1]: r for r in _rows((out / "train_runs.md").read_text(), "| monodepth2_wcl |")}
    assert set(runs) == {"none"}
    for row in runs.values():
        assert row[2] == "2 (0)" and row[4:7] == ["n/a", "n/a", "n/a"]
        assert re.fullmatch(r"\d+ \(validated, checkpoint\)", row[7]), row
