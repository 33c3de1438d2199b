"""Split files: plain text, one sample per line, in monodepth2's format.

* raw: ``<date>/<date>_drive_<NNNN>_sync <frame> <l|r>`` (``l`` -> image_02, ``r`` -> image_03)
* odometry: ``<sequence> <frame> <l|r>`` (sequence as an integer, e.g. ``9 0 l``)

``data.split`` is either a name under the project's ``splits/`` folder (``eigen_zhou``, ``eigen``, ``odom``...;
the repository's folder, or the copy packaged in the wheel: ``plgin_train.resources``) or a path to a folder
holding ``train_files.txt`` / ``val_files.txt`` / ``test_files.txt``.

A malformed line is reported as ``<split file> line <N>: '<text>': <what is wrong>`` (:class:`SplitLineError`),
with ``N`` the line's number in the file (blank lines count).
"""

from __future__ import annotations

from pathlib import Path

from plgin_train.resources import SPLITS_DIR

LINE_FORMAT = "'<folder> <frame> [l|r]'"


class SplitLineError(ValueError):
    """A malformed split line.

    Attributes:
        index: the line's position among the non-empty lines given to the dataset (0-based), when known,
            so that the caller holding the file can name its line number.
        reason: the message without any location.
    """

    def __init__(self, message: str, index: int | None = None, reason: str | None = None) -> None:
        super().__init__(message)
        self.index = index
        self.reason = reason if reason is not None else message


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


def read_split_lines(split: str | Path, mode: str, splits_dir: str | Path = SPLITS_DIR) -> list[tuple[int, str]]:
    """``(line number, stripped text)`` of the non-empty lines of a split's ``<mode>_files.txt``.

    Raises:
        FileNotFoundError: see :func:`split_file`.
        SplitLineError: a line is not ``<folder> <frame> [l|r]`` (:func:`parse_line`); names the file and line.
    """
    path = split_file(split, mode, splits_dir)
    try:
        with open(path) as handle:
            lines = [(number, line.strip()) for number, line in enumerate(handle, 1) if line.strip()]
    except UnicodeDecodeError as error:
        raise SplitLineError(f"{path}: not a text split file ({error})") from None
    for number, text in lines:
        try:
            parse_line(text)
        except ValueError as error:
            raise SplitLineError(f"{path} line {number}: {error}", reason=str(error)) from None
    return lines


def read_split(split: str | Path, mode: str, splits_dir: str | Path = SPLITS_DIR) -> list[str]:
    """Non-empty, stripped lines of a split's ``<mode>_files.txt`` (checked as in :func:`read_split_lines`)."""
    return [text for _, text in read_split_lines(split, mode, splits_dir)]


def parse_line(line: str) -> tuple[str, int, str]:
    """Split ``"<folder> <frame> <side>"`` into ``(folder, frame, side)``; side defaults to ``l``.

    Raises:
        ValueError: the line is malformed; the message quotes it and says what is wrong.
    """
    parts = line.split()
    if len(parts) not in (2, 3):
        raise ValueError(f"{line!r}: expected {LINE_FORMAT}, got {len(parts)} fields")
    side = parts[2] if len(parts) == 3 else "l"
    if side not in ("l", "r"):
        raise ValueError(f"{line!r}: the side must be 'l' or 'r', got {side!r}")
    try:
        frame = int(parts[1])
    except ValueError:
        raise ValueError(f"{line!r}: the frame must be an integer, got {parts[1]!r} (expected {LINE_FORMAT})") from None
    if frame < 0:
        raise ValueError(f"{line!r}: the frame must be >= 0, got {frame}")
    return parts[0], frame, side
