"""KITTI calibration files, Velodyne scans and their projection into camera images.

File formats (KITTI raw devkit): text lines ``KEY: v1 v2 ...``.

* ``<date>/calib_cam_to_cam.txt``: ``S_xx, K_xx, D_xx, R_xx, T_xx, S_rect_xx, R_rect_xx, P_rect_xx`` for
  cameras 00-03 (plus ``calib_time`` and ``corner_dist``). ``P_rect_0c`` (3x4) projects points of the
  *rectified camera 0* frame into rectified camera ``c``; ``R_rect_00`` rotates unrectified camera 0 into
  rectified camera 0.
* ``<date>/calib_velo_to_cam.txt``: ``R`` (3x3), ``T`` (3) Velodyne -> unrectified camera 0.
* ``<date>/calib_imu_to_velo.txt``: ``R``, ``T`` IMU -> Velodyne.
* odometry ``sequences/NN/calib.txt``: ``P0..P3`` (3x4) and ``Tr`` (3x4, Velodyne -> camera 0).

Every value the code uses is checked when it is read (:func:`require`): present, numeric (a line that is not
is reported with its number and text), of the right size and finite; projection matrices must also be
pinhole (:func:`require_projection`: ``fx, fy > 0`` and a last row ``0 0 1``), so a bad file fails when the
dataset is built, naming the file and the key, instead of as NaN losses or a singular matrix mid-training.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

DepthSource = Literal["camera_z", "lidar_x"]
Rounding = Literal["round", "monodepth2"]


class CalibrationError(ValueError):
    """A calibration file is missing, unreadable, lacks a key or holds a bad value; the message names the file."""


class CalibrationData(dict):
    """``{key: float64 array}`` of one calibration file, plus the lines that are not numbers.

    Attributes:
        non_numeric: ``{key: (line number, line text)}`` of the ``KEY: ...`` lines whose values are not all
            numbers (``calib_time`` legitimately; any other key the code needs is reported by :func:`require`).
    """

    def __init__(self) -> None:
        super().__init__()
        self.non_numeric: dict[str, tuple[int, str]] = {}


def read_calib_file(path: str | Path) -> CalibrationData:
    """Parse a KITTI calibration text file into ``{key: float64 array}`` (non-numeric lines: ``CalibrationData``)."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"calibration file not found: {path}")
    data = CalibrationData()
    try:
        with open(path) as handle:
            lines = list(handle)
    except (OSError, UnicodeDecodeError) as error:
        raise CalibrationError(f"cannot read calibration file {path}: {error}") from None
    for line_no, line in enumerate(lines, 1):
        if ":" not in line:
            continue
        key, value = line.split(":", 1)
        try:
            data[key.strip()] = np.array([float(v) for v in value.split()], dtype=np.float64)
        except ValueError:
            data.non_numeric[key.strip()] = (line_no, line.strip())  # e.g. calib_time: 09-Jan-2012 13:57:47
    if not data:
        raise CalibrationError(f"no numeric calibration entries in {path}")
    return data


def write_calib_file(path: str | Path, entries: dict[str, np.ndarray | str]) -> None:
    """Write ``{key: array or string}`` in KITTI's ``KEY: v1 v2 ...`` format (``%e`` like the devkit files)."""
    lines = []
    for key, value in entries.items():
        if isinstance(value, str):
            lines.append(f"{key}: {value}")
        else:
            flat = np.asarray(value, dtype=np.float64).reshape(-1)
            lines.append(f"{key}: " + " ".join(f"{v:.12e}" for v in flat))
    Path(path).write_text("\n".join(lines) + "\n")


def require(calib: dict[str, np.ndarray], key: str, size: int, path: str | Path) -> np.ndarray:
    """Return ``calib[key]`` checking it exists, is numeric, has ``size`` numbers and all are finite."""
    non_numeric = getattr(calib, "non_numeric", {})
    if key in non_numeric:
        line_no, text = non_numeric[key]
        raise CalibrationError(f"{path} line {line_no}: key '{key}' holds a value that is not a number: {text!r}")
    if key not in calib:
        raise CalibrationError(f"{path}: missing key '{key}' (found: {', '.join(sorted(calib))})")
    value = calib[key]
    if value.size != size:
        raise CalibrationError(f"{path}: key '{key}' has {value.size} values, expected {size}")
    if not np.all(np.isfinite(value)):
        raise CalibrationError(f"{path}: key '{key}' holds non-finite values (NaN or inf): {value.tolist()}")
    return value


def require_projection(calib: dict[str, np.ndarray], key: str, path: str | Path) -> np.ndarray:
    """A (3, 4) projection matrix ``calib[key]`` whose 3x3 part is a pinhole K (see :func:`check_pinhole`)."""
    projection = require(calib, key, 12, path).reshape(3, 4)
    check_pinhole(projection[:, :3], f"{path}: key '{key}'")
    return projection


def check_pinhole(K: np.ndarray, where: str) -> None:
    """Check that a 3x3 intrinsics matrix is an invertible pinhole camera: ``fx > 0``, ``fy > 0``, last row ``0 0 1``.

    That is what the geometry assumes (``plgin_train.geometry.camera.project`` reads depth from the last
    row); anything else (``fx = 0``, a zero row) is singular or not a camera and is reported with ``where``.
    """
    fx, fy = K[0, 0], K[1, 1]
    if not (fx > 0 and fy > 0):
        raise CalibrationError(f"{where}: not a camera matrix: fx = {fx:g}, fy = {fy:g} (both must be > 0)")
    if not np.allclose(K[2], (0.0, 0.0, 1.0), rtol=0.0, atol=1e-9):
        raise CalibrationError(
            f"{where}: not a pinhole projection: the last row of K is {K[2].tolist()}, expected [0, 0, 1]"
        )


def raw_projection(calib_dir: str | Path, cam: int = 2) -> tuple[np.ndarray, tuple[int, int]]:
    """Rectified projection matrix of camera ``cam`` and the image size, from a raw date folder.

    Returns:
        P_rect (3, 4) of ``calib_cam_to_cam.txt`` and ``(height, width)`` from ``S_rect_0c``.
    """
    path = Path(calib_dir) / "calib_cam_to_cam.txt"
    cam2cam = read_calib_file(path)
    p_rect = require_projection(cam2cam, f"P_rect_0{cam}", path)
    width, height = require(cam2cam, f"S_rect_0{cam}", 2, path)
    if not (width >= 1 and height >= 1):
        raise CalibrationError(f"{path}: key 'S_rect_0{cam}' must be a positive image size, got {width:g} x {height:g}")
    return p_rect, (int(round(height)), int(round(width)))


def velo_to_image_matrix(calib_dir: str | Path, cam: int = 2) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """The chain ``P_rect_0c . R_rect_00 . [R|T]_velo2cam`` of a raw date folder.

    Returns:
        P_velo2im (3, 4) mapping homogeneous Velodyne points to homogeneous pixels,
        velo2cam_rect (4, 4) mapping Velodyne points to the rectified camera-0 frame,
        ``(height, width)`` of the rectified image.
    """
    calib_dir = Path(calib_dir)
    cam2cam_path = calib_dir / "calib_cam_to_cam.txt"
    velo2cam_path = calib_dir / "calib_velo_to_cam.txt"
    cam2cam = read_calib_file(cam2cam_path)
    velo2cam = read_calib_file(velo2cam_path)
    velo_to_cam0 = np.eye(4)
    velo_to_cam0[:3, :3] = require(velo2cam, "R", 9, velo2cam_path).reshape(3, 3)
    velo_to_cam0[:3, 3] = require(velo2cam, "T", 3, velo2cam_path)
    r_rect = np.eye(4)
    r_rect[:3, :3] = require(cam2cam, "R_rect_00", 9, cam2cam_path).reshape(3, 3)
    p_rect = require_projection(cam2cam, f"P_rect_0{cam}", cam2cam_path)
    width, height = require(cam2cam, f"S_rect_0{cam}", 2, cam2cam_path)
    velo2cam_rect = r_rect @ velo_to_cam0
    return p_rect @ velo2cam_rect, velo2cam_rect, (int(round(height)), int(round(width)))


def load_velodyne_points(path: str | Path) -> np.ndarray:
    """Read a ``velodyne_points/data/*.bin`` scan: (N, 4) float32 x (forward), y (left), z (up), reflectance."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Velodyne scan not found: {path}")
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size % 4 != 0:
        raise ValueError(f"corrupt Velodyne scan {path}: {raw.size} floats is not a multiple of 4")
    return raw.reshape(-1, 4)


def velodyne_to_depth_map(
    calib_dir: str | Path,
    velo_path: str | Path,
    cam: int = 2,
    depth_source: DepthSource = "camera_z",
    rounding: Rounding = "round",
) -> np.ndarray:
    """Project a Velodyne scan into camera ``cam`` and return a sparse depth map (0 = no point).

    Args:
        calib_dir: the raw ``<date>`` folder holding the calibration files.
        velo_path: the ``.bin`` scan.
        cam: 2 (left colour) or 3 (right colour).
        depth_source: ``camera_z``, the geometric depth along the rectified camera-0 optical axis (equal to
            camera 2/3 z up to their few-millimetre offset along z); ``lidar_x``, the Velodyne forward
            coordinate, which is what monodepth2's legacy Eigen ground truth stores (~0.27 m more than z).
        rounding: pixel index of a projected point at continuous position (u, v): ``round`` uses
            ``round(u), round(v)`` (pixel centres at integer coordinates, the KITTI convention);
            ``monodepth2`` uses ``round(u) - 1, round(v) - 1``, the reference code's 1-pixel shift, kept
            for reproducing published numbers.

    Returns:
        (H, W) float32 depth in metres at the rectified image size ``S_rect_0c``; where several points
        land on one pixel the nearest is kept.
    """
    p_velo2im, velo2cam_rect, (height, width) = velo_to_image_matrix(calib_dir, cam)
    points = load_velodyne_points(velo_path)
    points = points[points[:, 0] >= 0]
    homogeneous = np.concatenate([points[:, :3], np.ones((len(points), 1), np.float32)], axis=1).astype(np.float64)
    projected = homogeneous @ p_velo2im.T
    z_im = projected[:, 2]
    keep = z_im > 1e-6
    projected, homogeneous, z_im = projected[keep], homogeneous[keep], z_im[keep]
    uv = projected[:, :2] / z_im[:, None]
    if rounding == "round":
        uv = np.round(uv)
    elif rounding == "monodepth2":
        uv = np.round(uv) - 1
    else:
        raise ValueError(f"unknown rounding '{rounding}' (expected 'round' or 'monodepth2')")
    if depth_source == "camera_z":
        depth = (homogeneous @ velo2cam_rect.T)[:, 2]
    elif depth_source == "lidar_x":
        depth = homogeneous[:, 0]
    else:
        raise ValueError(f"unknown depth_source '{depth_source}' (expected 'camera_z' or 'lidar_x')")
    u, v = uv[:, 0].astype(np.int64), uv[:, 1].astype(np.int64)
    inside = (u >= 0) & (v >= 0) & (u < width) & (v < height) & (depth > 0)
    u, v, depth = u[inside], v[inside], depth[inside]
    depth_map = np.full(height * width, np.inf)
    np.minimum.at(depth_map, v * width + u, depth)
    depth_map[np.isinf(depth_map)] = 0.0
    return depth_map.reshape(height, width).astype(np.float32)


def read_odometry_calib(path: str | Path) -> dict[str, np.ndarray]:
    """Odometry ``calib.txt``: ``{"P0".."P3": (3, 4), "Tr": (4, 4)}`` (Tr = Velodyne -> camera 0)."""
    calib = read_calib_file(path)
    out = {f"P{i}": require_projection(calib, f"P{i}", path) for i in range(4)}
    if "Tr" in calib:
        tr = np.eye(4)
        tr[:3] = require(calib, "Tr", 12, path).reshape(3, 4)
        out["Tr"] = tr
    return out


def read_odometry_poses(path: str | Path) -> np.ndarray:
    """``poses/NN.txt``: (N, 4, 4) pose of camera 0 at each frame in camera-0-at-frame-0 coordinates."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"odometry poses not found: {path}")
    try:
        values = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as error:  # numpy names the line and the text it could not read
        raise ValueError(f"{path}: expected 12 numbers per line (a 3x4 pose): {error}") from None
    if values.shape[1] != 12:
        raise ValueError(f"{path}: expected 12 numbers per line, got {values.shape[1]}")
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad.size:
        raise ValueError(f"{path} line {bad[0] + 1}: non-finite pose values (NaN or inf)")
    poses = np.tile(np.eye(4), (len(values), 1, 1))
    poses[:, :3, :] = values.reshape(-1, 3, 4)
    return poses
