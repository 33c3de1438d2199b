"""``plgin_train.data.download`` against an HTTP server on 127.0.0.1 serving zips of the synthetic KITTI trees.

The archives mirror KITTI's: ``raw_data/<drive>/<drive>_sync.zip`` holds ``<date>/<drive>_sync/...`` and
``raw_data/<date>_calib.zip`` holds ``<date>/calib_*.txt``; the odometry zips hold everything under
``dataset/``. The server logs every request (method, path, Range header, bytes sent) and can be told to fail
the next GETs of a path: ``cut`` (sends half of the body, then closes), ``500``, ``corrupt`` (one byte of a
member's data flipped, same length).
"""

from __future__ import annotations

import io
import threading
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from plgin_train.data import download
from plgin_train.data.download import PUBLIC_BASE_URL, Archive, Downloader, DownloadError, Retry

DATE = "2011_09_26"
FAST = Retry(attempts=3, backoff=0.0, timeout=10.0)


def zip_tree(root: Path, paths: list[Path], prefix: str = "") -> bytes:
    """A stored (uncompressed) zip of ``paths`` (files) named relative to ``root``, under ``prefix``."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as archive:
        for path in sorted(paths):
            archive.write(path, prefix + path.relative_to(root).as_posix())
    return buffer.getvalue()


def files_under(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.is_file()]


class Server:
    """A loopback HTTP server with byte-range support, a request log and injectable faults."""

    def __init__(self, files: dict[str, bytes]):
        self.files = files
        self.faults: dict[str, list[str]] = {}
        self.log: list[dict] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:  # keep the test output clean
                pass

            def do_HEAD(self) -> None:
                self.answer(body=False)

            def do_GET(self) -> None:
                self.answer(body=True)

            def answer(self, body: bool) -> None:
                path = self.path.lstrip("/")
                entry = {"method": self.command, "path": path, "range": self.headers.get("Range"), "sent": 0}
                server.log.append(entry)
                if path not in server.files:
                    self.send_error(404)
                    return
                data = server.files[path]
                fault = server.faults.get(path, []).pop(0) if body and server.faults.get(path) else None
                if fault == "500":
                    self.send_error(500)
                    return
                if fault == "corrupt":
                    data = corrupt(data)
                start = 0
                if body and entry["range"]:
                    start = int(entry["range"].removeprefix("bytes=").rstrip("-"))
                payload = data[start:]
                self.send_response(206 if start else 200)
                self.send_header("Content-Length", str(len(payload)))
                self.send_header("Accept-Ranges", "bytes")
                if start:
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                self.end_headers()
                if not body:
                    return
                if fault == "cut":
                    payload = payload[: len(payload) // 2]
                    self.close_connection = True
                try:
                    self.wfile.write(payload)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (a failing test)
                    return
                entry["sent"] = len(payload)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/"

    def gets(self, path: str) -> list[dict]:
        return [e for e in self.log if e["method"] == "GET" and e["path"] == path]

    def __enter__(self) -> Server:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def corrupt(data: bytes) -> bytes:
    """Flip one byte inside the largest member's stored data (the zip stays readable; its CRC fails)."""
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        info = max(archive.infolist(), key=lambda i: i.file_size)
        member = archive.read(info)
    offset = data.index(member) + len(member) // 2
    return data[:offset] + bytes([data[offset] ^ 0xFF]) + data[offset + 1 :]


@pytest.fixture(scope="module")
def raw_archives(synthetic_raw_root: Path) -> dict[str, bytes]:
    """URL path -> zip bytes, for the calibration of each date and each drive of the synthetic raw tree."""
    files = {}
    for date_dir in dates_of(synthetic_raw_root):
        files[f"raw_data/{date_dir.name}_calib.zip"] = zip_tree(
            synthetic_raw_root, sorted(date_dir.glob("calib_*.txt"))
        )
        for drive_dir in sorted(date_dir.glob("*_sync")):
            drive = drive_dir.name.removesuffix("_sync")
            files[f"raw_data/{drive}/{drive_dir.name}.zip"] = zip_tree(synthetic_raw_root, files_under(drive_dir))
    return files


def dates_of(root: Path) -> list[Path]:
    """The date folders of a raw tree (the session tree has two, of two image sizes)."""
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("20"))


def assert_same_dates(source: Path, copy: Path) -> None:
    dates = dates_of(source)
    assert [d.name for d in dates] == [d.name for d in dates_of(copy)]
    for date in dates:
        assert_same_tree(date, copy / date.name)


def archive_list(tmp_path: Path, paths: list[str]) -> Path:
    """A URL list in the format of splits/kitti_archives_to_download.txt."""
    listing = tmp_path / "archives.txt"
    listing.write_text("".join(PUBLIC_BASE_URL + p + "\n" for p in paths))
    return listing


def assert_same_tree(source: Path, copy: Path) -> None:
    names = sorted(p.relative_to(source) for p in files_under(source))
    assert names == sorted(p.relative_to(copy) for p in files_under(copy))
    for name in names:
        assert (source / name).read_bytes() == (copy / name).read_bytes(), name


def raw_downloader(out: Path, url: str, retry: Retry = FAST) -> Downloader:
    return Downloader(out, base_url=url, jobs=2, retry=retry, progress=False)


def test_split_selects_its_drives_and_their_calibration(synthetic_raw_root, raw_archives, tmp_path):
    """The synthetic split names drives 0001-0004 of two dates: 4 drive archives + 2 calibrations; an archive
    list entry that no split line names (drive 0009) is left out, and a drive missing from the list is an
    error naming it."""
    listed = download.read_archive_list(archive_list(tmp_path, [*raw_archives, "raw_data/x_0009/x_0009_sync.zip"]))
    chosen = download.raw_archives_for_split(str(synthetic_raw_root / "splits"), listed)
    assert sorted(a.path for a in chosen) == sorted(raw_archives)
    assert len(raw_archives) == 6 and sum(p.endswith("_calib.zip") for p in raw_archives) == 2
    assert len(download.raw_archives_for_split("all", listed)) == 7
    without = [a for a in listed if "2011_09_28_drive_0004" not in a.path]
    with pytest.raises(DownloadError, match="2011_09_28_drive_0004_sync.zip"):
        download.raw_archives_for_split(str(synthetic_raw_root / "splits"), without)


def test_real_archive_list_covers_the_eigen_splits():
    """Every drive of the shipped Eigen splits is in monodepth2's list (which has 66 archives, 5 of them the
    calibration of the 5 recording dates)."""
    listed = download.read_archive_list()
    assert len(listed) == 66 and sum(a.name.endswith("_calib.zip") for a in listed) == 5
    for split in ("eigen_zhou", "eigen", "eigen_full"):
        chosen = download.raw_archives_for_split(split, listed)
        drives = download.split_drives(split)
        assert len(chosen) == len(drives) + len({date for date, _ in drives})


def test_clean_download_extracts_the_kitti_layout(synthetic_raw_root, raw_archives, tmp_path):
    """Every archive is fetched once (one GET each), and the extracted tree is byte-identical to the source;
    a second run fetches nothing."""
    out = tmp_path / "kitti"
    with Server(raw_archives) as server:
        handled = raw_downloader(out, server.url).run([Archive(p) for p in raw_archives])
        assert len(handled) == 6
        assert all(len(server.gets(p)) == 1 for p in raw_archives)
        assert raw_downloader(out, server.url).run([Archive(p) for p in raw_archives]) == []
        assert len([e for e in server.log if e["method"] == "GET"]) == 6
    assert_same_dates(synthetic_raw_root, out)
    assert not list((out / ".download").glob("*.zip")) and not list((out / ".download").glob("*.tmp"))


def test_interrupted_download_resumes_without_refetching(synthetic_raw_root, raw_archives, tmp_path):
    """The connection drops after half of drive 0001's zip and the run (one attempt) fails, leaving the part
    and no drive folder. The next run asks for ``bytes=<half>-`` and the server sends exactly the rest:
    the two GETs together carry the file's size, no byte twice."""
    path = next(p for p in raw_archives if "drive_0001" in p)
    size = len(raw_archives[path])
    out = tmp_path / "kitti"
    with Server(raw_archives) as server:
        server.faults[path] = ["cut"]
        with pytest.raises(DownloadError, match="giving up after 1 attempts"):
            raw_downloader(out, server.url, Retry(1, 0.0, 10.0)).fetch_one(Archive(path), size)
        part = out / ".download" / f"{Path(path).name}.part"
        assert part.stat().st_size == size // 2
        assert not (out / DATE / f"{DATE}_drive_0001_sync").exists()
        raw_downloader(out, server.url).run([Archive(p) for p in raw_archives])
        first, second = server.gets(path)
    assert (first["range"], first["sent"]) == (None, size // 2)
    assert (second["range"], second["sent"]) == (f"bytes={size // 2}-", size - size // 2)
    assert_same_dates(synthetic_raw_root, out)


def test_dropped_connection_is_resumed_within_a_run(synthetic_raw_root, raw_archives, tmp_path):
    """With retries, a cut mid-file is continued in the same run from where it stopped."""
    path = next(p for p in raw_archives if "drive_0002" in p)
    size = len(raw_archives[path])
    drive = "2011_09_28/2011_09_28_drive_0002_sync"
    with Server(raw_archives) as server:
        server.faults[path] = ["cut"]
        raw_downloader(tmp_path, server.url).run([Archive(path)])
        assert [(e["range"], e["sent"]) for e in server.gets(path)] == [
            (None, size // 2),
            (f"bytes={size // 2}-", size - size // 2),
        ]
    assert_same_tree(synthetic_raw_root / drive, tmp_path / drive)


def test_corrupt_zip_is_detected_and_fetched_again(synthetic_raw_root, raw_archives, tmp_path):
    """The first copy of drive 0003 has one flipped byte: its CRC check fails, it is deleted and fetched in
    full again (two complete GETs); the extracted drive is the correct one."""
    path = next(p for p in raw_archives if "drive_0003" in p)
    bad = tmp_path / "bad.zip"
    bad.write_bytes(corrupt(raw_archives[path]))
    assert download.verify_zip(bad).startswith("CRC mismatch in member 2011_09_26/2011_09_26_drive_0003_sync/")
    with Server(raw_archives) as server:
        server.faults[path] = ["corrupt"]
        raw_downloader(tmp_path / "kitti", server.url).run([Archive(p) for p in raw_archives])
        assert [e["sent"] for e in server.gets(path)] == [len(raw_archives[path])] * 2
    assert_same_tree(synthetic_raw_root / DATE, tmp_path / "kitti" / DATE)


def test_404_fails_naming_the_url(raw_archives, tmp_path, capsys):
    """An archive the server does not have: exit status 1 and one line naming the URL; no retries."""
    listing = archive_list(tmp_path, [*raw_archives, "raw_data/2011_09_26_calib_missing.zip"])
    with Server(raw_archives) as server:
        status = download.main(
            [
                "kitti_raw",
                "--out",
                str(tmp_path / "kitti"),
                "--archive_list",
                str(listing),
                "--base_url",
                server.url,
                "--backoff",
                "0",
                "--no-progress",
            ]
        )
        missing = [e for e in server.log if e["path"].endswith("calib_missing.zip")]
    err = capsys.readouterr().err
    assert status == 1
    assert err.strip() == f"error: HTTP 404 Not Found for {server.url}raw_data/2011_09_26_calib_missing.zip"
    assert len(missing) == 1  # the HEAD; a 4xx is not retried


def test_500_is_retried_then_succeeds(synthetic_raw_root, raw_archives, tmp_path):
    """Two 500 answers, then the file: three GETs, and the drive is extracted."""
    path = next(p for p in raw_archives if "drive_0001" in p)
    with Server(raw_archives) as server:
        server.faults[path] = ["500", "500"]
        raw_downloader(tmp_path, server.url).run([Archive(p) for p in raw_archives])
        assert len(server.gets(path)) == 3
    assert_same_tree(synthetic_raw_root / DATE, tmp_path / DATE)


def test_dry_run_prints_counts_and_sizes(synthetic_raw_root, raw_archives, tmp_path, capsys):
    """Against the server the sizes are the HEAD lengths (the zips' byte counts); nothing is fetched."""
    listing = archive_list(tmp_path, list(raw_archives))
    total = sum(len(b) for b in raw_archives.values())
    with Server(raw_archives) as server:
        status = download.main(
            [
                "kitti_raw",
                "--out",
                str(tmp_path / "kitti"),
                "--archive_list",
                str(listing),
                "--split",
                str(synthetic_raw_root / "splits"),
                "--base_url",
                server.url,
                "--dry-run",
            ]
        )
        assert not server.gets(next(iter(raw_archives)))
    lines = capsys.readouterr().out.splitlines()
    assert status == 0 and not (tmp_path / "kitti").exists()
    assert lines[0] == (
        f"{synthetic_raw_root / 'splits'}: 6 archives (4 drives + 2 calibration), {download.format_bytes(total)}"
    )


def test_dry_run_without_network_says_sizes_are_unknown(tmp_path, capsys):
    """A closed port: every size is reported unknown, with the reason, after one attempt."""
    with Server({}) as server:
        url = server.url  # the port is closed once the server stops
    status = download.main(["kitti_raw", "--out", str(tmp_path), "--split", "eigen", "--base_url", url, "--dry-run"])
    line = capsys.readouterr().out.splitlines()[0]
    assert status == 0
    assert line.startswith("eigen: 33 archives (28 drives + 5 calibration), size unknown (no answer to HEAD")


def test_kitti_odom_drops_the_dataset_folder(synthetic_odom_root, tmp_path):
    """The three odometry archives (images + times, calibration, poses, all under ``dataset/``) merge into
    ``sequences/NN/`` and ``poses/`` as the synthetic tree has them."""
    sequences = synthetic_odom_root / "sequences"
    images = [p for p in files_under(sequences) if p.name != "calib.txt"]
    files = {
        "data_odometry_color.zip": zip_tree(synthetic_odom_root, images, "dataset/"),
        "data_odometry_calib.zip": zip_tree(synthetic_odom_root, sorted(sequences.glob("*/calib.txt")), "dataset/"),
        "data_odometry_poses.zip": zip_tree(
            synthetic_odom_root, files_under(synthetic_odom_root / "poses"), "dataset/"
        ),
    }
    with Server(files) as server:
        assert download.main(["kitti_odom", "--out", str(tmp_path), "--base_url", server.url, "--no-progress"]) == 0
    assert_same_tree(sequences, tmp_path / "sequences")
    assert_same_tree(synthetic_odom_root / "poses", tmp_path / "poses")


def test_not_enough_space_is_refused_before_fetching(raw_archives, tmp_path, monkeypatch):
    """Free space below downloads + contents (2 x the zip sizes here): an error stating both, no GET."""
    monkeypatch.setattr(download.shutil, "disk_usage", lambda path: type("Usage", (), {"free": 1000})())
    with Server(raw_archives) as server:
        with pytest.raises(
            DownloadError, match=r"6 archives need .* \(downloads \+ extracted contents\), .* 1.0 KB free"
        ):
            raw_downloader(tmp_path, server.url).run([Archive(p) for p in raw_archives])
        assert not [e for e in server.log if e["method"] == "GET"]
