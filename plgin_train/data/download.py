"""Download KITTI raw or odometry archives: only what a split needs, resumable, verified, extracted atomically.

``python -m plgin_train.data.download kitti_raw --out DIR [--split eigen_zhou eigen] [--jobs 4] [--dry-run]``
``python -m plgin_train.data.download kitti_odom --out DIR``

* kitti_raw reads ``splits/kitti_archives_to_download.txt`` (monodepth2's list of 66 archives) and keeps the
  drives that the split files name (every ``*_files*.txt`` of each ``--split``; ``all`` = the whole list), plus
  the calibration archive of each of their dates. kitti_odom fetches the colour images, calibration and poses.
* Each archive is downloaded into ``DIR/.download/<name>.part``, resumed with an HTTP ``Range`` request when
  a part exists (from an earlier run or an earlier attempt), retried with exponential backoff on connection
  errors and 5xx answers, refused on 4xx with an error naming the URL.
* A complete download is verified (the CRC of every member, ``zipfile.testzip``; a corrupt archive is deleted
  and fetched again), extracted into ``DIR/.download/<name>.tmp/`` and moved into place: folders that do not
  exist yet are renamed in whole, so an interrupted run never leaves a half-extracted drive. A finished
  archive leaves ``DIR/.download/<name>.done`` and is skipped by later runs; its zip is deleted unless
  ``--keep_zips``.
* Before anything is fetched, the archive sizes (HEAD requests) are added up and compared with the free space
  of ``DIR``: the pending downloads, plus their extracted contents (taken equal to the archive size: PNG images
  and binary scans barely compress), minus the parts already on disk.
* ``--dry-run`` prints, per split, the archive count and total size, and fetches nothing; sizes that HEAD
  cannot obtain (no network) are reported as unknown.

Only the standard library is used for HTTP (``urllib``), archives (``zipfile``) and parallelism
(``concurrent.futures``); tqdm draws one bar per file and one overall.
"""

from __future__ import annotations

import argparse
import http.client
import math
import os
import shutil
import socket
import sys
import threading
import time
import urllib.error
import urllib.request
import zipfile
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from plgin_train.data.splits import parse_line, resolve_split
from plgin_train.resources import SPLITS_DIR

#: The public KITTI mirror that monodepth2's archive list points to.
PUBLIC_BASE_URL = "https://s3.eu-central-1.amazonaws.com/avg-kitti/"
RAW_ARCHIVE_LIST = SPLITS_DIR / "kitti_archives_to_download.txt"
#: KITTI odometry: colour images (sequences/NN/image_2|3), calibration (sequences/NN/calib.txt), poses.
ODOMETRY_ARCHIVES = ("data_odometry_color.zip", "data_odometry_calib.zip", "data_odometry_poses.zip")
#: The odometry archives hold everything under this top folder, which is dropped on extraction.
ODOMETRY_TOP_FOLDER = "dataset"
STATE_DIR = ".download"
CHUNK_BYTES = 1 << 20
#: Answers retried like a dropped connection (besides every 5xx).
RETRIED_ERRORS = (urllib.error.URLError, ConnectionError, socket.timeout, TimeoutError, http.client.HTTPException)


class DownloadError(RuntimeError):
    """A download that cannot succeed (a 4xx answer, retries exhausted, a corrupt archive, no disk space).

    ``unreachable`` is True when the server could not be reached (connection errors until the retries ran out).
    """

    def __init__(self, message: str, unreachable: bool = False) -> None:
        super().__init__(message)
        self.unreachable = unreachable


@dataclass(frozen=True)
class Archive:
    """One archive: its path relative to the base URL and the prefix of member paths dropped on extraction."""

    path: str
    strip: str = ""

    @property
    def name(self) -> str:
        return self.path.rsplit("/", 1)[-1]

    def url(self, base_url: str) -> str:
        return base_url.rstrip("/") + "/" + self.path


@dataclass(frozen=True)
class Retry:
    """Retry policy: ``attempts`` tries in all, sleeping ``backoff * 2**k`` seconds after failure ``k``."""

    attempts: int = 6
    backoff: float = 2.0
    timeout: float = 60.0


# ------------------------------------------------------------------------------------------ what to fetch
def read_archive_list(path: str | Path = RAW_ARCHIVE_LIST) -> list[Archive]:
    """Archives of a URL list (one per line), as paths relative to the public base URL.

    Raises:
        DownloadError: a line that is not under ``PUBLIC_BASE_URL`` (names the file and line).
    """
    archives = []
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        if not line.startswith(PUBLIC_BASE_URL):
            raise DownloadError(f"{path}:{number}: expected a URL under {PUBLIC_BASE_URL}, got {line!r}")
        archives.append(Archive(line[len(PUBLIC_BASE_URL) :]))
    return archives


def split_drives(split: str) -> set[tuple[str, str]]:
    """``(date, drive)`` of every line of every ``*_files*.txt`` of a raw split (a name or a folder)."""
    folder = resolve_split(split)
    drives = set()
    for split_file in sorted(folder.glob("*_files*.txt")):
        for number, line in enumerate(split_file.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                path = parse_line(line)[0].strip("/")
            except ValueError as error:
                raise DownloadError(f"{split_file}:{number}: {error}") from None
            date, _, drive = path.partition("/")
            if not drive:
                raise DownloadError(f"{split_file}:{number}: expected '<date>/<drive>_sync', got {path!r}")
            drives.add((date, drive))
    return drives


def raw_archives_for_split(split: str, archives: Sequence[Archive]) -> list[Archive]:
    """The archives that split ``split`` needs (``all``: every archive), in list order.

    Raises:
        DownloadError: a drive or date calibration the split names is not in the archive list.
    """
    if split == "all":
        return list(archives)
    by_name = {a.name: a for a in archives}
    drives = split_drives(split)
    wanted = {f"{drive}.zip" for _, drive in drives} | {f"{date}_calib.zip" for date, _ in drives}
    absent = sorted(wanted - set(by_name))
    if absent:
        raise DownloadError(
            f"split {split} needs archives that the archive list lacks: {', '.join(absent[:5])}"
            + (f" (+{len(absent) - 5} more)" if len(absent) > 5 else "")
        )
    return [a for a in archives if a.name in wanted]


def odometry_archives() -> list[Archive]:
    return [Archive(name, strip=ODOMETRY_TOP_FOLDER + "/") for name in ODOMETRY_ARCHIVES]


# --------------------------------------------------------------------------------------------------- HTTP
def _with_retries(action: Callable[[], object], url: str, retry: Retry) -> object:
    """Run ``action`` (one HTTP exchange with ``url``); retry connection errors and 5xx, refuse 4xx."""
    for attempt in range(retry.attempts):
        try:
            return action()
        except urllib.error.HTTPError as error:
            if error.code < 500:
                raise DownloadError(f"HTTP {error.code} {error.reason} for {url}") from None
            failure: BaseException = error
        except RETRIED_ERRORS as error:
            failure = error
        if attempt + 1 < retry.attempts:
            time.sleep(retry.backoff * 2**attempt)
    unreachable = not isinstance(failure, urllib.error.HTTPError)
    raise DownloadError(f"{url}: giving up after {retry.attempts} attempts: {failure}", unreachable)


def remote_size(url: str, retry: Retry) -> int | None:
    """Content-Length of a HEAD request (None when the server states none)."""

    def head() -> int | None:
        request = urllib.request.Request(url, method="HEAD")
        with urllib.request.urlopen(request, timeout=retry.timeout) as response:
            length = response.headers.get("Content-Length")
            return int(length) if length is not None else None

    return _with_retries(head, url, retry)  # type: ignore[return-value]


def fetch(
    url: str, part: Path, size: int | None, retry: Retry, bar: tqdm | None = None, total_bar: tqdm | None = None
) -> None:
    """Download ``url`` into ``part``, continuing from the bytes already in it (HTTP Range).

    Each attempt asks for ``bytes=<len(part)>-``; a 206 answer is appended, a 200 (the server ignored the range)
    restarts the file, a 416 means the part already holds ``size`` bytes (else it restarts). An attempt that
    stops early (a dropped connection) is retried from where it stopped.
    """

    def attempt() -> None:
        have = part.stat().st_size if part.exists() else 0
        if size is not None and have == size:
            return
        if size is not None and have > size:
            part.unlink()
            have = 0
        request = urllib.request.Request(url, headers={"Range": f"bytes={have}-"} if have else {})
        try:
            response = urllib.request.urlopen(request, timeout=retry.timeout)
        except urllib.error.HTTPError as error:
            if error.code == 416:
                part.unlink()  # the part does not fit the remote file: start again
                raise ConnectionError(f"range {have}- not satisfiable, restarting") from None
            raise
        with response:
            if have and response.status != 206:
                have = 0  # the server sent the whole file
            mode = "ab" if have else "wb"
            expected = response.headers.get("Content-Length")
            received = 0
            if bar is not None:
                bar.reset(total=size)
                bar.update(have)
            with open(part, mode) as handle:
                while chunk := response.read(CHUNK_BYTES):
                    handle.write(chunk)
                    received += len(chunk)
                    for progress in (bar, total_bar):
                        if progress is not None:
                            progress.update(len(chunk))
            if expected is not None and received < int(expected):
                raise ConnectionError(f"connection closed after {have + received} bytes")

    _with_retries(attempt, url, retry)


# ------------------------------------------------------------------------------------------ verification
def verify_zip(path: Path) -> str | None:
    """None if every member's CRC matches, else why not (the first bad member, or an unreadable archive)."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as error:
        return f"not a readable zip archive ({error})"
    return None if bad is None else f"CRC mismatch in member {bad}"


def extract_atomically(path: Path, out: Path, strip: str, work: Path) -> None:
    """Extract ``path`` into ``work`` then move it into ``out``, dropping the member prefix ``strip``.

    A folder absent from ``out`` is moved in whole (one rename), so a drive appears complete or not at all;
    a folder that exists (a date folder holding other drives) is merged into, one entry at a time.
    """
    if work.exists():
        shutil.rmtree(work)  # left by an interrupted run
    with zipfile.ZipFile(path) as archive:
        needed = sum(info.file_size for info in archive.infolist())
        free = shutil.disk_usage(out).free
        if needed > free:
            raise DownloadError(
                f"extracting {path.name} needs {format_bytes(needed)}, {out} has {format_bytes(free)} free"
            )
        archive.extractall(work)
    source = work / strip if strip else work
    if not source.is_dir():
        raise DownloadError(f"{path.name}: expected its members under '{strip}'")
    _merge_move(source, out)
    shutil.rmtree(work)


def _merge_move(source: Path, target: Path) -> None:
    target.mkdir(parents=True, exist_ok=True)
    for entry in sorted(source.iterdir()):
        destination = target / entry.name
        if entry.is_dir() and destination.is_dir():
            _merge_move(entry, destination)
        else:
            if destination.is_dir():
                shutil.rmtree(destination)
            os.replace(entry, destination)


# -------------------------------------------------------------------------------------------------- runs
def format_bytes(count: float | None) -> str:
    """``1234567`` -> ``"1.2 MB"`` (decimal units, as disk sizes are sold); None -> ``"unknown"``."""
    if count is None:
        return "unknown"
    if count < 1000:
        return f"{int(count)} B"
    exponent = min(int(math.log10(count) // 3), 4)
    return f"{count / 1000**exponent:.1f} {('KB', 'MB', 'GB', 'TB')[exponent - 1]}"


@dataclass
class Downloader:
    """Downloads, verifies and extracts archives into ``out`` (see the module docstring)."""

    out: Path
    base_url: str = PUBLIC_BASE_URL
    jobs: int = 4
    retry: Retry = Retry()  # frozen, so one shared default is safe
    keep_zips: bool = False
    progress: bool = True
    #: Why the server could not be reached, after ``sizes(give_up_offline=True)`` gave up ("" otherwise).
    unreachable: str = field(default="", init=False)

    @property
    def state(self) -> Path:
        return self.out / STATE_DIR

    def done(self, archive: Archive) -> bool:
        return (self.state / f"{archive.name}.done").is_file()

    def sizes(self, archives: Sequence[Archive], give_up_offline: bool = False) -> dict[str, int | None]:
        """HEAD sizes by archive name; with ``give_up_offline`` an unreachable server marks this and the
        remaining sizes unknown instead of raising (after one attempt each, not the retry policy)."""
        sizes: dict[str, int | None] = {}
        retry = Retry(1, 0.0, min(self.retry.timeout, 10.0)) if give_up_offline else self.retry
        offline = False
        for archive in archives:
            if offline:
                sizes[archive.name] = None
                continue
            try:
                sizes[archive.name] = remote_size(archive.url(self.base_url), retry)
            except DownloadError as error:
                if not (give_up_offline and error.unreachable):
                    raise
                offline = True
                self.unreachable = str(error)
                sizes[archive.name] = None
        return sizes

    def bytes_on_disk(self, archive: Archive) -> int:
        """Bytes of ``archive`` already downloaded (its complete zip, or its part)."""
        for path in (self.state / archive.name, self.state / f"{archive.name}.part"):
            if path.exists():
                return path.stat().st_size
        return 0

    def check_space(self, pending: Sequence[Archive], sizes: dict[str, int | None]) -> None:
        """Raise ``DownloadError`` when the pending archives and their contents cannot fit."""
        needed = 0
        for archive in pending:
            size = sizes[archive.name] or 0
            needed += max(size - self.bytes_on_disk(archive), 0) + size
        free = shutil.disk_usage(self.out).free
        if needed > free:
            raise DownloadError(
                f"{len(pending)} archives need {format_bytes(needed)} (downloads + extracted "
                f"contents), {self.out} has {format_bytes(free)} free"
            )

    def run(self, archives: Sequence[Archive]) -> list[str]:
        """Fetch, verify and extract every archive not done yet; returns the names handled in this run."""
        self.out.mkdir(parents=True, exist_ok=True)
        self.state.mkdir(exist_ok=True)
        pending = [a for a in archives if not self.done(a)]
        if not pending:
            return []
        sizes = self.sizes(pending)
        self.check_space(pending, sizes)
        known = sum(s or 0 for s in sizes.values())
        on_disk = sum(self.bytes_on_disk(a) for a in pending)
        total_bar = tqdm(
            total=known,
            initial=on_disk,
            unit="B",
            unit_scale=True,
            desc=f"{len(pending)} archives",
            disable=not self.progress,
            position=0,
        )
        slots = list(range(1, self.jobs + 1))
        lock = threading.Lock()

        def one(archive: Archive) -> str:
            with lock:
                slot = slots.pop(0)
            try:
                with tqdm(
                    total=sizes[archive.name],
                    unit="B",
                    unit_scale=True,
                    desc=archive.name,
                    leave=False,
                    disable=not self.progress,
                    position=slot,
                ) as bar:
                    self.fetch_one(archive, sizes[archive.name], bar, total_bar)
            finally:
                with lock:
                    slots.append(slot)
            return archive.name

        try:
            with ThreadPoolExecutor(max_workers=self.jobs) as pool:
                return list(pool.map(one, pending))
        finally:
            total_bar.close()

    def fetch_one(
        self, archive: Archive, size: int | None, bar: tqdm | None = None, total_bar: tqdm | None = None
    ) -> None:
        """Download (resuming), verify (refetching a corrupt archive up to ``retry.attempts`` times), extract."""
        url = archive.url(self.base_url)
        self.state.mkdir(parents=True, exist_ok=True)
        part = self.state / f"{archive.name}.part"
        zipped = self.state / archive.name
        for _attempt in range(self.retry.attempts):
            if not zipped.exists():
                fetch(url, part, size, self.retry, bar, total_bar)
                os.replace(part, zipped)
            problem = verify_zip(zipped)
            if problem is None:
                break
            zipped.unlink()  # corrupt: fetch it again from the start
        else:
            raise DownloadError(f"{url}: the archive is still corrupt after {self.retry.attempts} downloads: {problem}")
        extract_atomically(zipped, self.out, archive.strip, self.state / f"{archive.name}.tmp")
        if not self.keep_zips:
            zipped.unlink()
        (self.state / f"{archive.name}.done").write_text(f"{url}\n")


def describe(
    label: str, archives: Sequence[Archive], sizes: dict[str, int | None], raw: bool, unreachable: str = ""
) -> str:
    """One dry-run line: count (raw: drives and calibration archives) and total size, with how many sizes are
    unknown and, when the server was unreachable, why."""
    calib = sum(a.name.endswith("_calib.zip") for a in archives) if raw else 0
    known = [sizes[a.name] for a in archives if sizes.get(a.name) is not None]
    unknown = len(archives) - len(known)
    if unknown == len(archives):
        size = f"size unknown ({unreachable or 'the server states no sizes'})"
    elif unknown:
        size = f"at least {format_bytes(sum(known))} ({unknown} sizes unknown)"
    else:
        size = format_bytes(sum(known))
    extra = f" ({len(archives) - calib} drives + {calib} calibration)" if calib else ""
    return f"{label}: {len(archives)} archives{extra}, {size}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="plgin-train download", description=__doc__.split("\n")[0])
    parser.add_argument("dataset", choices=("kitti_raw", "kitti_odom"))
    parser.add_argument("--out", required=True, type=Path, help="dataset root to fill")
    parser.add_argument(
        "--split",
        nargs="+",
        default=["all"],
        help="kitti_raw: splits whose drives to fetch (names under splits/ or folders), or all",
    )
    parser.add_argument("--jobs", type=int, default=4, help="parallel downloads")
    parser.add_argument("--base_url", default=PUBLIC_BASE_URL, help="mirror to fetch from (default: the public one)")
    parser.add_argument(
        "--archive_list",
        type=Path,
        default=RAW_ARCHIVE_LIST,
        help="kitti_raw: URL list (default: splits/kitti_archives_to_download.txt)",
    )
    parser.add_argument("--dry-run", action="store_true", help="print what would be fetched and its size")
    parser.add_argument("--keep_zips", action="store_true", help="keep the archives after extraction")
    parser.add_argument("--retries", type=int, default=6, help="attempts per request")
    parser.add_argument("--backoff", type=float, default=2.0, help="seconds before the first retry (doubling)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds without data before a retry")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point; returns the exit status (1 with a one-line error on failure)."""
    args = build_parser().parse_args(argv)
    if args.jobs < 1 or args.retries < 1:
        print("error: --jobs and --retries must be >= 1", file=sys.stderr)
        return 2
    retry = Retry(args.retries, args.backoff, args.timeout)
    downloader = Downloader(args.out, args.base_url, args.jobs, retry, args.keep_zips, not args.no_progress)
    try:
        if args.dataset == "kitti_raw":
            listed = read_archive_list(args.archive_list)
            per_split = {split: raw_archives_for_split(split, listed) for split in args.split}
        else:
            per_split = {"kitti_odom": odometry_archives()}
        union = list({a.name: a for archives in per_split.values() for a in archives}.values())
        if args.dry_run:
            # offline, the first failed HEAD marks every size unknown rather than retrying each archive
            sizes = downloader.sizes(union, give_up_offline=True) if union else {}
            raw = args.dataset == "kitti_raw"
            why = f"no answer to HEAD requests: {downloader.unreachable}" if downloader.unreachable else ""
            for label, archives in per_split.items():
                print(describe(label, archives, sizes, raw, why))
            if len(per_split) > 1:
                print(describe("together", union, sizes, raw, why))
            done = sum(downloader.done(a) for a in union)
            print(f"{done} of {len(union)} already in {args.out}; nothing fetched (--dry-run)")
            return 0
        handled = downloader.run(union)
    except (DownloadError, FileNotFoundError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(
        f"{len(handled)} archives fetched and extracted, {len(union) - len(handled)} were already there; "
        f"data in {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
