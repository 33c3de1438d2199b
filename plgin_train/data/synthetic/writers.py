"""The KITTI writers of the synthetic street: calibration files, the raw and odometry layouts (frames rendered in
worker processes), split files, the ground truth and its loaders. Layouts: ``plgin_train.data.synthetic``."""

from __future__ import annotations

import datetime as dt
import json
import multiprocessing
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from plgin_train.data.calib import write_calib_file
from plgin_train.data.synthetic.raycast import render_view_hits, scan_velodyne
from plgin_train.data.synthetic.scene import (
    BASELINES,
    DATES,
    FPS,
    KITTI_DATES,
    SKY_DEPTH,
    SPLIT_MARGIN,
    Calibration,
    SyntheticDataError,
    date_size,
    drive_world,
    exposure_gains,
    make_calibration,
    rotation_from_rotvec,
)

#: The calibration files' ``calib_time``.
_CALIB_TIME = "09-Jan-2012 13:57:47"


def write_raw_calibration(date_dir: Path, calib: Calibration) -> None:
    """Write ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt`` and ``calib_imu_to_velo.txt``.

    The unrectified cameras are given small orientation offsets ``R_0c`` and the rectifying rotations that
    undo them, ``R_rect_0c = R_rect_00 R_0c^T`` and ``T_0c = R_0c R_rect_00^T (b_c, 0, 0)``, so that every
    rectified camera c satisfies ``X_c = R_rect_00 X_cam0 + (b_c, 0, 0)`` as ``P_rect_0c`` states.
    """
    date_width, date_height = KITTI_DATES[calib.date][:2]
    width_raw = int(round(calib.width * 1392 / date_width))
    height_raw = int(round(calib.height * 512 / date_height))
    entries: dict[str, np.ndarray | str] = {"calib_time": _CALIB_TIME, "corner_dist": np.array([9.95e-02])}
    unrect_offsets = {
        0: (0.0, 0.0, 0.0),
        1: (0.002, 0.001, -0.0015),
        2: (-0.0012, 0.0021, 0.0008),
        3: (0.0018, -0.0009, 0.0013),
    }
    distortion = np.array([-3.7e-01, 2.0e-01, 2.2e-03, 1.4e-03, -7.2e-02])
    for cam in range(4):
        r_0c = rotation_from_rotvec(unrect_offsets[cam])
        r_rect_0c = calib.r_rect_00 @ r_0c.T
        t_0c = r_0c @ calib.r_rect_00.T @ np.array([BASELINES[cam], 0.0, 0.0])
        k_raw = calib.K.copy()
        k_raw[0, 2] += (width_raw - calib.width) / 2
        k_raw[1, 2] += (height_raw - calib.height) / 2
        entries[f"S_0{cam}"] = np.array([width_raw, height_raw], dtype=np.float64)
        entries[f"K_0{cam}"] = k_raw
        entries[f"D_0{cam}"] = distortion
        entries[f"R_0{cam}"] = r_0c
        entries[f"T_0{cam}"] = t_0c
        entries[f"S_rect_0{cam}"] = np.array([calib.width, calib.height], dtype=np.float64)
        entries[f"R_rect_0{cam}"] = r_rect_0c
        entries[f"P_rect_0{cam}"] = calib.p_rect(cam)
    write_calib_file(date_dir / "calib_cam_to_cam.txt", entries)
    write_calib_file(
        date_dir / "calib_velo_to_cam.txt",
        {
            "calib_time": _CALIB_TIME,
            "R": calib.cam0_T_velo[:3, :3],
            "T": calib.cam0_T_velo[:3, 3],
            "delta_f": np.zeros(2),
            "delta_c": np.zeros(2),
        },
    )
    write_calib_file(
        date_dir / "calib_imu_to_velo.txt",
        {
            "calib_time": _CALIB_TIME,
            "R": rotation_from_rotvec((0.0008, -0.0148, 0.0002)),
            "T": np.array([-0.8086759, 0.3195559, -0.7997231]),
        },
    )


def write_odometry_calibration(path: Path, calib: Calibration) -> None:
    """Write an odometry ``calib.txt``: P0..P3 and Tr = Velodyne -> rectified camera 0 (3x4 each)."""
    entries: dict[str, np.ndarray | str] = {f"P{cam}": calib.p_rect(cam) for cam in range(4)}
    entries["Tr"] = calib.rect_T_velo(0)[:3]
    write_calib_file(path, entries)


@dataclass(frozen=True)
class _FrameTask:
    """Everything a worker needs to render and write one frame (small, picklable)."""

    seed: int
    drive: int
    n_frames: int
    frame: int
    height: int
    width: int
    date: str
    moving_cars: int
    gain: float
    images: tuple[str, str]  # camera 2, camera 3
    depths: tuple[str, str]
    velodyne: str | None
    masks: tuple[str, str] | None  # moving-car masks, None without moving cars


def camera_world_poses(seed: int, drive: int, n_frames: int, calib: Calibration, cam: int) -> np.ndarray:
    """(N, 4, 4) ``world <- rectified camera cam`` at each frame of a drive."""
    world_T_velo, _ = drive_world(seed, drive, n_frames)
    return world_T_velo @ np.linalg.inv(calib.rect_T_velo(cam))


def relative_poses(world_T_cam: np.ndarray) -> np.ndarray:
    """(N, 4, 4) camera pose at each frame in the coordinates of the same camera at frame 0."""
    poses = np.linalg.inv(world_T_cam[0]) @ world_T_cam
    poses[0] = np.eye(4)  # exactly, not up to rounding
    return poses


def _render_frame(task: _FrameTask) -> None:
    world_T_velo, scene = drive_world(task.seed, task.drive, task.n_frames, task.moving_cars)
    scene = scene.at_frame(task.frame)
    calib = make_calibration(task.height, task.width, task.date)
    for index, cam in enumerate((2, 3)):
        world_T_cam = world_T_velo[task.frame] @ np.linalg.inv(calib.rect_T_velo(cam))
        rgb, depth, box = render_view_hits(scene, world_T_cam, calib.K, task.height, task.width, gain=task.gain)
        if not cv2.imwrite(task.images[index], np.ascontiguousarray(rgb[:, :, ::-1])):
            raise OSError(f"could not write image {task.images[index]}")
        np.save(task.depths[index], depth)
        if task.masks is not None:
            # the pixels whose centre ray (the depth map's) hits a moving car first
            moving = np.zeros(box.shape, dtype=bool)
            on_box = box >= 0
            moving[on_box] = scene.moving[box[on_box]]
            if not cv2.imwrite(task.masks[index], moving.astype(np.uint8) * 255):
                raise OSError(f"could not write mask {task.masks[index]}")
    if task.velodyne is not None:
        scan_velodyne(scene, world_T_velo[task.frame]).tofile(task.velodyne)


def _run_tasks(tasks: list[_FrameTask], workers: int, progress: bool, desc: str) -> None:
    bar = tqdm(total=len(tasks), desc=desc, unit="frame", disable=not progress)
    if workers == 1:
        for task in tasks:
            _render_frame(task)
            bar.update()
    else:
        # fork (as torch's DataLoader does) avoids re-importing torch in every worker; workers use numpy only
        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        context = multiprocessing.get_context(method)
        with context.Pool(min(workers, len(tasks))) as pool:
            for _ in pool.imap_unordered(_render_frame, tasks, chunksize=1):
                bar.update()
    bar.close()


#: Largest ``exposure`` amplitude (a gain of 1 +- 0.5).
MAX_EXPOSURE = 0.5


def _check_arguments(
    height: int,
    width: int,
    count_name: str,
    count: int,
    n_frames: int,
    workers: int,
    n_dates: int,
    n_test: int,
    moving_cars: int,
    exposure: float,
) -> None:
    """Sizes >= 16, at least 2 drives (at least one for the test split and one for train/val), 5 frames (the
    splits need +-2 neighbours), 1-5 dates (no more than the drives), moving cars >= 0, exposure in [0, 0.5]."""
    checks = (
        ("height", height, 16),
        ("width", width, 16),
        (count_name, count, 2),
        ("n_frames", n_frames, 2 * SPLIT_MARGIN + 1),
        ("workers", workers, 1),
        ("n_dates", n_dates, 1),
        ("n_test_drives", n_test, 1),
        ("moving_cars", moving_cars, 0),
    )
    for name, value, low in checks:
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
            raise SyntheticDataError(f"{name} must be an integer, got {value!r}")
        if value < low:
            raise SyntheticDataError(f"{name} must be >= {low}, got {value}")
    if height > 4096 or width > 8192:
        raise SyntheticDataError(f"image size {height}x{width} is too large (at most 4096x8192)")
    if n_dates > min(len(DATES), count):
        raise SyntheticDataError(
            f"n_dates must be at most {len(DATES)} (KITTI's dates) and at most {count_name} ({count}), got {n_dates}"
        )
    if n_test >= count:
        raise SyntheticDataError(
            f"n_test_drives must be less than {count_name} ({count}) so that train/val keep a drive, got {n_test}"
        )
    if (
        isinstance(exposure, bool)
        or not isinstance(exposure, (int, float, np.floating, np.integer))
        or not (0.0 <= exposure <= MAX_EXPOSURE)
    ):
        raise SyntheticDataError(f"exposure must be a number in [0, {MAX_EXPOSURE}], got {exposure!r}")


def _prepare_out(out: str | Path, overwrite: bool) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SyntheticDataError(f"output path {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise SyntheticDataError(f"output folder {out} exists and is not empty (pass overwrite=True / --overwrite)")
        if not (out / "synthetic_gt" / "meta.json").is_file():
            raise SyntheticDataError(
                f"refusing to overwrite {out}: it is not empty and holds no synthetic_gt/meta.json from this generator"
            )
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _timestamp_lines(date: str, drive: int, n_frames: int) -> list[str]:
    year, month, day = (int(part) for part in date.split("_"))
    start = dt.datetime(year, month, day, 13, 2, 25) + dt.timedelta(minutes=7 * drive)
    lines = []
    for frame in range(n_frames):
        nanoseconds = 964389445 + frame * (1_000_000_000 // FPS)
        stamp = start + dt.timedelta(seconds=nanoseconds // 1_000_000_000)
        lines.append(f"{stamp:%Y-%m-%d %H:%M:%S}.{nanoseconds % 1_000_000_000:09d}")
    return lines


def _write_poses(path: Path, poses: np.ndarray) -> None:
    np.savetxt(path, poses[:, :3, :].reshape(len(poses), 12), fmt="%.9e")


def _split_frames(
    rng: np.random.Generator,
    folders: list[str],
    groups: list[str],
    n_frames: int,
    digits: int,
    val_fraction: float = 0.2,
) -> tuple[list[str], list[str]]:
    """Train/val lines: every frame with both neighbours at +-2, one random side each, ~20 % to val.

    ``groups`` names each folder's date: a date that drew no val line gets its last train line moved to val,
    so that val mixes the dates (and image sizes) as train does.
    """
    train: list[tuple[str, str]] = []
    val: list[tuple[str, str]] = []
    for folder, group in zip(folders, groups):
        for frame in range(SPLIT_MARGIN, n_frames - SPLIT_MARGIN):
            line = f"{folder} {frame:0{digits}d} {'l' if rng.random() < 0.5 else 'r'}"
            (val if rng.random() < val_fraction else train).append((group, line))
    for group in dict.fromkeys(groups):
        if not any(g == group for g, _ in val):
            last = max(i for i, (g, _) in enumerate(train) if g == group)
            val.append(train.pop(last))
    return [line for _, line in train], [line for _, line in val]


def _write_meta(out: Path, meta: dict[str, object], complete: bool) -> None:
    """``synthetic_gt/meta.json``, written first (it marks the folder as this generator's, for ``overwrite``)
    with ``complete: false`` and rewritten with ``complete: true`` once every frame is on disk."""
    meta = {
        **meta,
        "complete": complete,
        "sky_depth": SKY_DEPTH,
        "depth": "z of the rectified colour camera at pixel centres (metres, float32); 0 = sky",
    }
    (out / "synthetic_gt").mkdir(parents=True, exist_ok=True)
    (out / "synthetic_gt" / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")


def _generate(
    kind: str,
    out: str | Path,
    height: int,
    width: int,
    count: int,
    n_frames: int,
    seed: int,
    workers: int,
    progress: bool,
    overwrite: bool,
    n_dates: int,
    n_test: int,
    moving_cars: int,
    exposure: float,
) -> Path:
    """The body of :func:`generate_raw` (``kind="raw"``, ``count`` drives) and :func:`generate_odom`
    (``kind="odom"``, ``count`` sequences).

    The two trees differ only in their folder and file names and in the files beside the images (raw: the
    date folders' calibration, per-camera timestamps and Velodyne scans; odometry: per-sequence calib.txt,
    times.txt and camera-0 poses); the ground truth, the frame tasks, the splits and meta.json are written
    alike. Drive ``k`` is rendered from ``(seed, k)`` and recorded on date ``k mod n_dates`` in both, so
    odometry sequence ``k`` shows raw drive ``k + 1``, at the same size and calibration.
    """
    raw = kind == "raw"
    count_name = "n_drives" if raw else "n_sequences"
    _check_arguments(height, width, count_name, count, n_frames, workers, n_dates, n_test, moving_cars, exposure)
    exposure = float(exposure)
    out = _prepare_out(out, overwrite)
    dates = DATES[:n_dates]
    drive_dates = [dates[drive % n_dates] for drive in range(count)]
    calibs = {date: make_calibration(*date_size(date, height, width), date) for date in dates}
    if raw:
        names = [f"{date}/{date}_drive_{drive + 1:04d}_sync" for drive, date in enumerate(drive_dates)]
        listing: dict[str, object] = {"folders": names, "test_folders": names[-n_test:]}
    else:
        names = [f"{sequence:02d}" for sequence in range(count)]
        listing = {"sequences": names, "test_sequences": names[-n_test:]}
    drives_meta = [
        {"folder": name, "date": date, "height": calibs[date].height, "width": calibs[date].width}
        for name, date in zip(names, drive_dates)
    ]
    meta = {
        "kind": kind,
        "height": height,
        "width": width,
        count_name: count,
        "n_frames": n_frames,
        "seed": seed,
        "n_dates": n_dates,
        "dates": list(dates),
        "sizes": {date: [calibs[date].height, calibs[date].width] for date in dates},
        "n_test_drives": n_test,
        "moving_cars": moving_cars,
        "exposure": exposure,
        **listing,
        "drives": drives_meta,
    }
    _write_meta(out, meta, complete=False)
    if raw:
        for date in dates:
            (out / date).mkdir()
            write_raw_calibration(out / date, calibs[date])
    # Camera folder suffix and frame-name width (read back by _camera_suffix and _gt_folder).
    suffixes = {cam: f"0{cam}" if raw else f"{cam}" for cam in (2, 3)}
    digits = 10 if raw else 6
    tasks = []
    for drive, (name, date) in enumerate(zip(names, drive_dates)):
        calib = calibs[date]
        gt_dir = out / "synthetic_gt" / name
        if raw:
            drive_dir = out / name
            image_dirs = {cam: drive_dir / f"image_{suffixes[cam]}" / "data" for cam in (2, 3)}
            velodyne_dir: Path | None = drive_dir / "velodyne_points" / "data"
            stamps = "\n".join(_timestamp_lines(date, drive, n_frames)) + "\n"
            for data_dir in (*image_dirs.values(), velodyne_dir):
                data_dir.mkdir(parents=True)
                (data_dir.parent / "timestamps.txt").write_text(stamps)
        else:
            drive_dir = out / "sequences" / name
            image_dirs = {cam: drive_dir / f"image_{suffixes[cam]}" for cam in (2, 3)}
            velodyne_dir = None
            for image_dir in image_dirs.values():
                image_dir.mkdir(parents=True)
            write_odometry_calibration(drive_dir / "calib.txt", calib)
            (drive_dir / "times.txt").write_text("".join(f"{frame / FPS:.6e}\n" for frame in range(n_frames)))
            (out / "poses").mkdir(exist_ok=True)
            poses = relative_poses(camera_world_poses(seed, drive, n_frames, calib, 0))
            _write_poses(out / "poses" / f"{name}.txt", poses)
        for cam in (2, 3):
            (gt_dir / f"depth_{suffixes[cam]}").mkdir(parents=True)
            if moving_cars:
                (gt_dir / f"moving_{suffixes[cam]}").mkdir()
            poses = relative_poses(camera_world_poses(seed, drive, n_frames, calib, cam))
            _write_poses(gt_dir / f"poses_{suffixes[cam]}.txt", poses)
        gains = exposure_gains(seed, drive, n_frames, exposure)
        if exposure:
            (gt_dir / "exposure.txt").write_text("".join(f"{gain:.9f}\n" for gain in gains))
        for frame in range(n_frames):
            stem = f"{frame:0{digits}d}"
            tasks.append(
                _FrameTask(
                    seed,
                    drive,
                    n_frames,
                    frame,
                    calib.height,
                    calib.width,
                    date,
                    moving_cars,
                    float(gains[frame]),
                    images=tuple(str(image_dirs[cam] / f"{stem}.png") for cam in (2, 3)),
                    depths=tuple(str(gt_dir / f"depth_{suffixes[cam]}" / f"{stem}.npy") for cam in (2, 3)),
                    velodyne=None if velodyne_dir is None else str(velodyne_dir / f"{stem}.bin"),
                    masks=tuple(str(gt_dir / f"moving_{suffixes[cam]}" / f"{stem}.png") for cam in (2, 3))
                    if moving_cars
                    else None,
                )
            )
    if raw:
        # Split lines name raw frames by folder and 10-digit frame; the test split is the test drives' middles.
        rng, split_folders, split_digits = np.random.default_rng([seed, 3]), names[:-n_test], 10
        test_files = {
            "test_files.txt": [
                f"{name} {frame:010d} l"
                for name in names[-n_test:]
                for frame in range(SPLIT_MARGIN, n_frames - SPLIT_MARGIN)
            ]
        }
    else:
        # Odometry lines name the sequence and frame as plain numbers; each test sequence has its own file
        # with every frame.
        rng, split_folders, split_digits = np.random.default_rng([seed, 4]), [str(int(n)) for n in names[:-n_test]], 1
        test_files = {
            f"test_files_{name}.txt": [f"{int(name)} {frame} l" for frame in range(n_frames)]
            for name in names[-n_test:]
        }
    train, val = _split_frames(rng, split_folders, drive_dates[:-n_test], n_frames, split_digits)
    splits = out / "splits"
    splits.mkdir()
    for file_name, lines in (("train_files.txt", train), ("val_files.txt", val), *test_files.items()):
        (splits / file_name).write_text("\n".join(lines) + "\n")
    _run_tasks(tasks, workers, progress, f"synthetic {kind}")
    _write_meta(out, meta, complete=True)
    return out


def generate_raw(
    out: str | Path,
    height: int = 192,
    width: int = 640,
    n_drives: int = 3,
    n_frames: int = 60,
    seed: int = 0,
    workers: int = 2,
    progress: bool = True,
    overwrite: bool = False,
    n_dates: int = 2,
    n_test_drives: int = 1,
    moving_cars: int = 0,
    exposure: float = 0.0,
) -> Path:
    """Write a synthetic KITTI raw tree (see the package docstring) and return its root.

    Args:
        out: root folder; must be absent or empty unless ``overwrite`` (which only replaces an earlier output
            of this generator).
        height, width: rectified image size of the 2011_09_26 drives (>= 16); the other dates' sizes are
            KITTI's scaled by the same factors (:func:`date_size`).
        n_drives: drives ``<date>/<date>_drive_0001_sync``, ``..._0002_sync``... (numbered across dates; >= 2).
        n_frames: frames per drive (>= 5, so that the splits have frames with neighbours at +-2).
        seed: scene and trajectory seed; the same seed gives identical files.
        workers: processes rendering frames in parallel.
        progress: show a tqdm progress bar.
        overwrite: replace an earlier output of this generator at ``out``.
        n_dates: recording dates (1-5, at most the number of drives): the first ``n_dates`` of
            :data:`DATES`, each with its own image size and calibration; drive ``k`` (0-based) is on date
            ``k mod n_dates``. 1 gives the single-date, single-size layout.
        n_test_drives: the last ``n_test_drives`` drives form the test split (>= 1, fewer than the drives).
        moving_cars: cars per drive driving along the street (0 = a static street); their per-frame
            masks are written to the ground truth (:func:`load_moving_mask`).
        exposure: per-frame exposure gain amplitude in [0, 0.5] (0 = off): the images of frame i are scaled
            by ``1 + exposure * w_i`` (:func:`load_exposure`); depth and Velodyne are unaffected.
    """
    return _generate(
        "raw",
        out,
        height,
        width,
        n_drives,
        n_frames,
        seed,
        workers,
        progress,
        overwrite,
        n_dates,
        n_test_drives,
        moving_cars,
        exposure,
    )


def generate_odom(
    out: str | Path,
    height: int = 192,
    width: int = 640,
    n_sequences: int = 3,
    n_frames: int = 60,
    seed: int = 0,
    workers: int = 2,
    progress: bool = True,
    overwrite: bool = False,
    n_dates: int = 2,
    n_test_drives: int = 1,
    moving_cars: int = 0,
    exposure: float = 0.0,
) -> Path:
    """Write a synthetic KITTI odometry tree (see the package docstring) and return its root.

    Args:
        out: root folder; must be absent or empty unless ``overwrite``.
        height, width: image size of the sequences recorded on 2011_09_26 (>= 16); sequence ``k`` has the
            size and calibration of date ``k mod n_dates``.
        n_sequences: sequences ``00``, ``01``... (>= 2); the last ``n_test_drives`` are the test sequences.
        n_frames: frames per sequence (>= 5, so that the splits have frames with neighbours at +-2).
        seed: scene and trajectory seed; the same seed gives identical files.
        workers: processes rendering frames in parallel.
        progress: show a tqdm progress bar.
        overwrite: replace an earlier output of this generator at ``out``.
        n_dates: recording dates (1-5, at most the number of drives): the first ``n_dates`` of
            :data:`DATES`, each with its own image size and calibration; sequence ``k`` is on date
            ``k mod n_dates``. 1 gives the single-date, single-size layout.
        n_test_drives: the last ``n_test_drives`` sequences are tested, one ``test_files_<NN>.txt`` each.
        moving_cars: cars per drive driving along the street (0 = a static street); their per-frame
            masks are written to the ground truth (:func:`load_moving_mask`).
        exposure: per-frame exposure gain amplitude in [0, 0.5] (0 = off): the images of frame i are scaled
            by ``1 + exposure * w_i`` (:func:`load_exposure`); depth and Velodyne are unaffected.
    """
    return _generate(
        "odom",
        out,
        height,
        width,
        n_sequences,
        n_frames,
        seed,
        workers,
        progress,
        overwrite,
        n_dates,
        n_test_drives,
        moving_cars,
        exposure,
    )


# ------------------------------------------------------------------------------------------ ground truth


def _gt_folder(root: str | Path, folder: str) -> tuple[Path, str, int]:
    """GT folder, camera-folder suffix style and frame-name width of a raw drive or odometry sequence."""
    root = Path(root)
    folder = str(folder).strip("/")
    if folder.isdigit():
        return root / "synthetic_gt" / f"{int(folder):02d}", "odom", 6
    return root / "synthetic_gt" / folder, "raw", 10


def _camera_suffix(side: str, style: str) -> str:
    if side not in ("l", "r"):
        raise SyntheticDataError(f"side must be 'l' or 'r', got {side!r}")
    cam = 2 if side == "l" else 3
    return f"0{cam}" if style == "raw" else f"{cam}"


def load_dense_depth(root: str | Path, folder: str, frame: int, side: str = "l") -> np.ndarray:
    """Dense ground-truth depth of one synthetic frame.

    Args:
        root: the generator's output folder.
        folder: raw ``<date>/<date>_drive_<NNNN>_sync`` or odometry sequence (``"09"`` or ``"9"``).
        frame: frame index.
        side: ``l`` (camera 2) or ``r`` (camera 3).

    Returns:
        (H, W) float32 z-depth of that rectified colour camera in metres, 0 where the pixel sees the sky.
    """
    gt_dir, style, digits = _gt_folder(root, folder)
    path = gt_dir / f"depth_{_camera_suffix(side, style)}" / f"{int(frame):0{digits}d}.npy"
    if not path.is_file():
        raise SyntheticDataError(f"synthetic depth not found: {path}")
    return np.load(path)


def load_camera_poses(root: str | Path, folder: str, side: str = "l") -> np.ndarray:
    """Ground-truth poses of a synthetic colour camera.

    Returns:
        (N, 4, 4) pose of the camera at each frame in the coordinates of the same camera at frame 0
        (``cam(0) <- cam(i)``; maps points of frame i's camera frame into frame 0's).
    """
    gt_dir, style, _ = _gt_folder(root, folder)
    path = gt_dir / f"poses_{_camera_suffix(side, style)}.txt"
    if not path.is_file():
        raise SyntheticDataError(f"synthetic camera poses not found: {path}")
    values = np.loadtxt(path, dtype=np.float64, ndmin=2)
    poses = np.tile(np.eye(4), (len(values), 1, 1))
    poses[:, :3, :] = values.reshape(-1, 3, 4)
    return poses


def load_moving_mask(root: str | Path, folder: str, frame: int, side: str = "l") -> np.ndarray:
    """Moving-car mask of one synthetic frame (written when generated with ``moving_cars > 0``).

    Args:
        root, folder, frame, side: as :func:`load_dense_depth`.

    Returns:
        (H, W) bool: True where the ray through the pixel centre (the ray of the dense depth) hits a
        moving car first.
    """
    gt_dir, style, digits = _gt_folder(root, folder)
    path = gt_dir / f"moving_{_camera_suffix(side, style)}" / f"{int(frame):0{digits}d}.png"
    if not path.is_file():
        raise SyntheticDataError(f"synthetic moving-car mask not found: {path} (generated with moving_cars=0?)")
    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise SyntheticDataError(f"unreadable synthetic moving-car mask: {path}")
    return mask > 127


def load_exposure(root: str | Path, folder: str) -> np.ndarray:
    """(N,) float64 exposure gain of each frame of a drive or sequence (written when ``exposure > 0``); both
    colour cameras of a frame share it."""
    gt_dir, _, _ = _gt_folder(root, folder)
    path = gt_dir / "exposure.txt"
    if not path.is_file():
        raise SyntheticDataError(f"synthetic exposure gains not found: {path} (generated with exposure=0?)")
    return np.loadtxt(path, dtype=np.float64, ndmin=1)
