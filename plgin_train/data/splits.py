"""Split files: plain text, one sample per line, in monodepth2's format.

* raw: ``<date>/<date>_drive_<NNNN>_sync <frame> <l|r>`` (``l`` -> image_02, ``r`` -> image_03)
* odometry: ``<sequence> <frame> <l|r>`` (sequence as an integer, e.g. ``9 0 l``)

``data.split`` is either a name under the project's ``splits/`` folder (``eigen_zhou``, ``eigen``, ``odom``...;
the repository's folder, or the copy packaged in the wheel: ``plgin_train.resources``) or a path to a folder
holding ``train_files.txt`` / ``val_files.txt`` / ``test_files.txt``.
"""

from __future__ import annotations

from pathlib import Path

from plgin_train.resources import SPLITS_DIR


def resolve_split(split: str | Path, splits_dir: str | Path = SPLITS_DIR) -> Path:
    """Return the folder of a split given by name (under ``splits_dir``) or by path."""
    candidate = Path(split).expanduser()
    if candidate.is_dir():
        return candidate
    named = Path(splits_dir) / str(split)
    if named.is_dir():
        return named
    known = sorted(p.name for p in Path(splits_dir).iterdir() if p.is_dir()) if Path(splits_dir).is_dir() else []
    raise FileNotFoundError(
        f"data.split '{split}' is neither a folder nor a split name under {splits_dir} (known: {', '.join(known)})"
    )


def split_file(split: str | Path, mode: str, splits_dir: str | Path = SPLITS_DIR) -> Path:
    """Path of ``<mode>_files.txt`` (mode: train, val, test, or e.g. ``test_files_09``) of a split."""
    folder = resolve_split(split, splits_dir)
    name = mode if mode.endswith(".txt") else (mode + ".txt" if "files" in mode else f"{mode}_files.txt")
    path = folder / name
    if not path.is_file():
        available = sorted(p.name for p in folder.glob("*.txt"))
        raise FileNotFoundError(f"split file not found: {path} (the split folder holds: {', '.join(available)})")
    return path


def read_split(split: str | Path, mode: str, splits_dir: str | Path = SPLITS_DIR) -> list[str]:
    """Non-empty, stripped lines of a split's ``<mode>_files.txt``."""
    with open(split_file(split, mode, splits_dir)) as handle:
        return [line.strip() for line in handle if line.strip()]


def parse_line(line: str) -> tuple[str, int, str]:
    """Split ``"<folder> <frame> <side>"`` into ``(folder, frame, side)``; side defaults to ``l``."""
    parts = line.split()
    if len(parts) not in (2, 3):
        raise ValueError(f"malformed split line {line!r}: expected '<folder> <frame> [l|r]'")
    side = parts[2] if len(parts) == 3 else "l"
    if side not in ("l", "r"):
        raise ValueError(f"malformed split line {line!r}: side must be 'l' or 'r'")
    return parts[0], int(parts[1]), side
