"""Check that a dataset holds every file a split needs, before a run finds out at its first epoch.

``python -m plgin_train.data.check --data_path DIR --split eigen_zhou [--odom] [--config NAME] [--full]``

Every split file of the split folder (``train_files.txt``, ``val_files.txt``, ``test_files*.txt``) is read
and each line classified; a line may have several problems and is counted once under each:

* ``missing target image``: the line's own frame;
* ``missing neighbour frames``: a source frame of the frame ids (``--frame_ids``, or the config's) of a train
  or val line (test lines need only their target frame: the Eigen test split has frame-0 lines);
* ``missing or bad calibration``: the intrinsics file cannot be read or holds a bad value (raw:
  ``<date>/calib_cam_to_cam.txt``; odometry: ``sequences/NN/calib.txt``), or for raw test lines
  ``<date>/calib_velo_to_cam.txt`` is absent;
* ``missing Velodyne scan``: raw test lines only (the ground truth of the evaluation);
* ``unreadable image``: an existing image that does not decode: by default the first target image of every
  drive / sequence and camera is decoded (a sample that catches a wrong conversion), with ``--full`` every
  image a line references.

Existence is checked with one directory listing per folder, so the Eigen splits take seconds. The images
are those the dataset would read: ``.png`` or ``.jpg`` (``data.png``), from the resized cache of the
training size when there is one (``plgin_train.data.prepare``); where a target image is missing but exists
with the other extension, the report says which flag reads it. The exit status is 1 when any line has a
problem; the report gives the counts and the first examples of each. Training runs the same check at
start-up (:func:`check_config`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from plgin_train.data.build import DATASETS, resolve_split_folder
from plgin_train.data.kitti import KittiRawDataset, _DirectoryListing, _KittiDataset, read_image
from plgin_train.data.splits import read_split

if TYPE_CHECKING:
    from plgin_train.config import Config

PROBLEMS = (
    "missing target image",
    "missing neighbour frames",
    "missing or bad calibration",
    "missing Velodyne scan",
    "unreadable image",
)
EXAMPLES = 3


class DataCheckError(FileNotFoundError):
    """The data check found lines with missing or unreadable files; the message is the report (printed whole by
    the entry points: ``plgin_train.errors.one_line``)."""

    is_report = True


@dataclass
class SplitReport:
    """Counts of one split file: ``lines``, and per problem the lines that have it, each with its reason."""

    name: str
    lines: int = 0
    problems: dict[str, list[str]] = field(default_factory=lambda: {p: [] for p in PROBLEMS})
    bad: set[int] = field(default_factory=set)  # numbers of the lines with any problem
    hints: list[str] = field(default_factory=list)  # what would fix the problems, once each

    def add(self, problem: str, number: int, line: str, detail: str) -> None:
        self.problems[problem].append(f"line {number} '{line}': {detail}")
        self.bad.add(number)

    @property
    def bad_lines(self) -> int:
        return len(self.bad)

    @property
    def ok(self) -> int:
        return self.lines - self.bad_lines

    def counts(self) -> dict[str, int]:
        return {problem: len(examples) for problem, examples in self.problems.items()}

    def format(self) -> str:
        found = [f"{len(v)} with {p}" for p, v in self.problems.items() if v]
        lines = [f"  {self.name}: {self.lines} lines, {self.ok} OK" + "".join(f", {f}" for f in found)]
        for problem, examples in self.problems.items():
            for example in examples[:EXAMPLES]:
                lines.append(f"      {problem}: {example}")
            if len(examples) > EXAMPLES:
                lines.append(f"      {problem}: ... {len(examples) - EXAMPLES} more")
        return "\n".join(lines)


@dataclass
class DataReport:
    """The reports of every split file checked, and what was checked."""

    header: str
    splits: list[SplitReport]

    @property
    def ok(self) -> bool:
        return all(s.bad_lines == 0 for s in self.splits)

    def format(self) -> str:
        verdict = "everything a run needs is there" if self.ok else "problems found (a run would fail)"
        hints = list(dict.fromkeys(hint for s in self.splits for hint in s.hints))
        return "\n".join([self.header, *(s.format() for s in self.splits), *(f"hint: {h}" for h in hints), verdict])


def split_modes(folder: Path) -> list[str]:
    """Stems of the split files in ``folder``: train, val, then the test files."""
    stems = [p.stem for p in folder.glob("*_files*.txt")]
    order = {"train_files": 0, "val_files": 1}
    return sorted(stems, key=lambda s: (order.get(s, 2), s))


def check_split_file(dataset: _KittiDataset, name: str, lines: Sequence[str], full: bool, test: bool) -> SplitReport:
    """Classify every line of one split file (see the module docstring); ``dataset`` gives the paths."""
    report = SplitReport(name, len(lines))
    listing = _DirectoryListing()
    calibration: dict[tuple[str, str], str | None] = {}
    decoded: dict[str, str | None] = {}
    sampled: set[tuple[str, str]] = set()
    frame_ids = dataset.frame_ids
    depth = test and isinstance(dataset, KittiRawDataset)
    for number, (line, (folder, frame, side)) in enumerate(zip(lines, dataset.samples), 1):
        line = line.strip()
        images = {f: dataset.image_path(folder, frame + f, side) for f in frame_ids}
        present = {f: listing.exists(p) for f, p in images.items()}
        if not present[0]:
            report.add("missing target image", number, line, images[0])
            other = _other_extension(images[0])
            if other and listing.exists(other) and not report.hints:
                flag = "--png (data.png=true)" if other.endswith(".png") else "no --png (data.png=false)"
                found, wanted = Path(other).suffix, Path(images[0]).suffix
                report.hints.append(f"the missing {wanted} images exist as {found} files: use {flag}")
        absent = [images[f] for f in frame_ids if f != 0 and not present[f]]
        if absent:
            report.add("missing neighbour frames", number, line, ", ".join(absent))
        if (folder, side) not in calibration:
            calibration[(folder, side)] = _calibration_problem(dataset, folder, side, depth)
        if calibration[(folder, side)]:
            report.add("missing or bad calibration", number, line, calibration[(folder, side)])
        if depth:
            scan = dataset.velodyne_path(folder, frame)  # type: ignore[attr-defined]  (raw only: see ``depth``)
            if not listing.exists(scan):
                report.add("missing Velodyne scan", number, line, scan)
        to_decode = [images[f] for f in frame_ids if present[f]] if full else []
        if not full and present[0] and (folder, side) not in sampled:
            sampled.add((folder, side))
            to_decode = [images[0]]
        unreadable = []
        for path in to_decode:
            if path not in decoded:
                decoded[path] = _decode_problem(path)
            if decoded[path]:
                unreadable.append(decoded[path])
        if unreadable:
            report.add("unreadable image", number, line, "; ".join(unreadable))
    return report


def _other_extension(path: str) -> str | None:
    """The same image path with the other of the two extensions the datasets read (.png / .jpg)."""
    stem, suffix = path.rsplit(".", 1) if "." in Path(path).name else (path, "")
    return {"png": f"{stem}.jpg", "jpg": f"{stem}.png"}.get(suffix)


def _calibration_problem(dataset: _KittiDataset, folder: str, side: str, depth: bool) -> str | None:
    try:
        dataset.intrinsics(folder, side, (0, 0))
    except (OSError, ValueError, KeyError) as error:
        return str(error)
    if depth:
        velo = dataset.root / folder.split("/")[0] / "calib_velo_to_cam.txt"
        if not velo.is_file():
            return f"calibration file not found: {velo}"
    return None


def _decode_problem(path: str) -> str | None:
    try:
        read_image(path)
    except OSError as error:
        return str(error)
    return None


def check_data(
    data_path: str | Path,
    split: str,
    dataset: str = "kitti_raw",
    frame_ids: Sequence[int] = (0, -1, 1),
    png: bool = False,
    height: int = 192,
    width: int = 640,
    use_resized: bool = True,
    modes: Sequence[str] | None = None,
    full: bool = False,
) -> DataReport:
    """Check the split files ``modes`` (default: all of the split folder) of ``split`` against ``data_path``.

    Raises:
        FileNotFoundError: the split (or one of ``modes``) does not exist.
        ValueError: a malformed split line (names the file and line).
    """
    folder = resolve_split_folder(split, str(data_path))
    modes = list(modes) if modes is not None else split_modes(folder)
    cls = DATASETS.get(dataset, where="data.dataset")
    reports = []
    probe = None
    for mode in modes:
        lines = read_split(folder, mode)
        if not lines:
            reports.append(SplitReport(f"{mode}.txt"))
            continue
        # the evaluations read a test line's own frame only (odometry snippets are runs of consecutive lines)
        ids = [0] if mode.startswith("test") else list(frame_ids)
        probe = cls(
            root=str(Path(data_path).expanduser()),
            filenames=lines,
            height=height,
            width=width,
            frame_ids=ids,
            scales=[0],
            png=png,
            use_resized=use_resized,
            check_files=False,
        )
        reports.append(check_split_file(probe, f"{mode}.txt", lines, full, mode.startswith("test")))
    images = getattr(probe, "image_root", data_path) if probe is not None else data_path
    header = (
        f"data check of {data_path} (images from {images}), split {split} ({folder}): {dataset}, "
        f"frame ids {list(frame_ids)}, {'.png' if png else '.jpg'}, "
        f"{'every image decoded' if full else 'one image per drive and camera decoded'}"
    )
    return DataReport(header, reports)


def check_config(cfg: Config, full: bool = False) -> DataReport:
    """The start-up check of a training run: the train and val split files (and the test file of the
    evaluation after training), with the config's data settings.

    Raises:
        DataCheckError: with the report, when any line has a problem.
    """
    data = cfg.data
    folder = resolve_split_folder(data.split, data.path)
    modes = [m for m in ("train_files", "val_files") if (folder / f"{m}.txt").is_file()]
    report = check_data(
        data.path,
        data.split,
        data.dataset,
        data.frame_ids,
        data.png,
        data.height,
        data.width,
        data.use_resized,
        modes,
        full,
    )
    if cfg.eval.after_training and data.dataset == "kitti_raw":
        split = cfg.eval.split or data.split
        test = check_data(
            data.path,
            split,
            data.dataset,
            [0],
            data.png,
            data.height,
            data.width,
            data.use_resized,
            ["test_files"],
            full,
        )
        report.splits += test.splits
    if not report.ok:
        raise DataCheckError(report.format())
    return report


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point: prints the report; 0 when nothing is missing, 1 otherwise, 2 on bad input."""
    parser = argparse.ArgumentParser(prog="plgin-train check", description=__doc__.split("\n")[0])
    parser.add_argument("--data_path", required=True, type=Path, help="dataset root")
    parser.add_argument("--split", default=None, help="split name under splits/ or a folder (default: the config's)")
    parser.add_argument("--odom", action="store_true", help="KITTI odometry layout (default: raw)")
    parser.add_argument("--config", default=None, help="take frame ids, image format and size from this config")
    parser.add_argument("--frame_ids", type=int, nargs="+", default=None, help="default: the config's, or 0 -1 1")
    parser.add_argument("--png", action="store_true", default=None, help="images are .png (default: the config's)")
    parser.add_argument("--full", action="store_true", help="decode every image (slow)")
    args = parser.parse_args(argv)
    from plgin_train.config import load_config
    from plgin_train.registry import ConfigError

    try:
        data = load_config(args.config).data
    except ConfigError as error:
        print(f"config error: {error}", file=sys.stderr)
        return 2
    dataset = "kitti_odom" if args.odom else ("kitti_raw" if args.config is None else data.dataset)
    try:
        report = check_data(
            args.data_path,
            args.split or data.split,
            dataset,
            args.frame_ids or data.frame_ids,
            data.png if args.png is None else args.png,
            data.height,
            data.width,
            data.use_resized,
            full=args.full,
        )
    except (FileNotFoundError, ValueError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(report.format())
    return 0 if report.ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
