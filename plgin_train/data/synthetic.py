"""Synthetic KITTI-format data: a procedural street rendered into the exact raw and odometry layouts.

``python -m plgin_train.data.synthetic {raw,odom} --out DIR [--height 192 --width 640 --drives 3 --frames 60
--seed 0 --workers 2]`` ray-casts a street (textured ground plane, building facades, parked cars, poles,
hedges, sky) from a vehicle driving ~1 m per frame with gentle yaw oscillations, and writes:

raw (``generate_raw``)::

    DIR/2011_09_26/calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt
    DIR/2011_09_26/2011_09_26_drive_<NNNN>_sync/image_02/data/<frame:010d>.png   (and image_03)
    DIR/2011_09_26/2011_09_26_drive_<NNNN>_sync/image_0{2,3}/timestamps.txt
    DIR/2011_09_26/2011_09_26_drive_<NNNN>_sync/velodyne_points/data/<frame:010d>.bin, timestamps.txt
    DIR/splits/{train,val,test}_files.txt            (test = the last drive only)
    DIR/synthetic_gt/2011_09_26/2011_09_26_drive_<NNNN>_sync/depth_0{2,3}/<frame:010d>.npy, poses_0{2,3}.txt

odometry (``generate_odom``)::

    DIR/sequences/<NN>/image_{2,3}/<frame:06d>.png, calib.txt (P0..P3, Tr), times.txt
    DIR/poses/<NN>.txt                              (rectified camera 0 poses, KITTI convention)
    DIR/splits/{train,val}_files.txt, test_files_<NN>.txt   (test = the last sequence, every frame)
    DIR/synthetic_gt/<NN>/depth_{2,3}/<frame:06d>.npy, poses_{2,3}.txt

Both also write ``DIR/synthetic_gt/meta.json`` (the generation parameters). No ``oxts`` is written.

Geometry follows KITTI exactly. Frames: *world* (x forward along the street, y left, z up, ground z = 0);
*Velodyne* = vehicle frame (x forward, y left, z up, 1.73 m above the ground); *camera 0* (unrectified,
x right, y down, z forward) with ``X_cam0 = [R|T]_velo2cam X_velo``; *rectified camera 0* with
``X_rect = R_rect_00 X_cam0`` (a 0.46 deg rotation, so code that skips it is off by ~1 px per 120 px of focal
length); rectified colour camera c with ``X_c = X_rect + (b_c, 0, 0)``, i.e.
``P_rect_0c = K [I | (b_c, 0, 0)]`` with b_2 = +0.06 m and b_3 = -0.48 m (camera 3 is 0.54 m right of
camera 2). A world point projects to camera c by ``P_rect_0c R_rect_00 [R|T]_velo2cam X_velo``. The
intrinsics are KITTI's (f = 721.5377, cx = 609.5593, cy = 172.854 at 1242x375) scaled to the chosen size,
with pixel centres at integer coordinates. The calibration does not depend on the seed.

Ground truth: the dense depth is the z coordinate (along the optical axis) of rectified colour camera c at
each pixel centre, float32 metres; **sky pixels hold 0 ("no depth")**. Camera poses are 4x4
``cam_c(frame 0) <- cam_c(frame i)`` transforms written as 12 numbers per line like KITTI's
``poses/NN.txt``. Velodyne scans are instantaneous (no rolling-scan distortion): 64 beams from +2 to -24.8
deg, 0.4 deg azimuth steps over 360 deg, returns within 80 m, reflectance = surface albedo.

Textures are deterministic functions of world coordinates (a surface point has the same colour in every
frame), shaded per face with a fixed sun (Lambertian), band-limited by the pixel footprint and rendered
with 2x2 supersampling so that they do not alias. Odometry sequence k shows the same street and motion as
raw drive k + 1 for the same seed and frame count (like KITTI's odometry sequences, which are raw drives).
"""

from __future__ import annotations

import argparse
import datetime as dt
import functools
import json
import multiprocessing
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from plgin_train.data.calib import write_calib_file
from plgin_train.errors import USER_ERRORS, add_debug_flag, one_line

#: The raw date folder used for every drive.
DATE = "2011_09_26"
#: KITTI's rectified image size and intrinsics (2011_09_26), scaled to the requested size.
KITTI_WIDTH, KITTI_HEIGHT = 1242, 375
KITTI_FOCAL, KITTI_CX, KITTI_CY = 721.5377, 609.5593, 172.854
#: ``P_rect_0c[0, 3] / f``: the x offset of rectified camera c from rectified camera 0 (metres).
BASELINES = {0: 0.0, 1: -0.5372, 2: 0.06, 3: -0.48}
#: Velodyne (= vehicle frame origin) height above the ground.
VELO_HEIGHT = 1.73
#: Depth written for pixels that see the sky.
SKY_DEPTH = 0.0
#: Frames per second of the cameras and the scanner.
FPS = 10
#: Velodyne returns farther than this are dropped.
VELO_MAX_RANGE = 80.0
#: Frames at each end of a drive left out of the splits so that offsets -2..2 always exist.
SPLIT_MARGIN = 2

_R_RECT_ROTVEC = (0.004, -0.006, 0.0035)  # 0.46 deg
_VELO_ROTVEC = (0.0066, -0.0032, 0.0045)  # 0.49 deg
_VELO_T = (-0.004069766, -0.07631618, -0.2717806)
_VELO_BASE_R = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
_CALIB_TIME = "09-Jan-2012 13:57:47"
_ROAD_HALF = 5.5  # carriageway plus parking strips
_LANE_EDGE = 3.5
_KERB = 5.7
_SIDEWALK = 9.0
_BUILDING, _CAR, _POLE, _HEDGE = 0, 1, 2, 3
_NOISE_SIZE = 256


class SyntheticDataError(ValueError):
    """Bad generator arguments, an unusable output folder or missing synthetic ground truth."""


def rotation_from_rotvec(rotvec: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """Rodrigues' formula: (3,) axis * angle (radians) -> (3, 3) rotation matrix."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.eye(3)
    k = rotvec / angle
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * skew + (1.0 - np.cos(angle)) * skew @ skew


def _translation(x: float) -> np.ndarray:
    out = np.eye(4)
    out[0, 3] = x
    return out


@dataclass(frozen=True)
class Calibration:
    """The synthetic rig at one image size.

    Attributes:
        K: (3, 3) intrinsics shared by the rectified cameras.
        height, width: rectified image size.
        r_rect_00: (3, 3) unrectified camera 0 -> rectified camera 0.
        cam0_T_velo: (4, 4) Velodyne -> unrectified camera 0 (``calib_velo_to_cam.txt``).
    """

    K: np.ndarray
    height: int
    width: int
    r_rect_00: np.ndarray
    cam0_T_velo: np.ndarray

    def p_rect(self, cam: int) -> np.ndarray:
        """(3, 4) ``P_rect_0c``: rectified camera 0 points -> homogeneous pixels of camera ``cam``."""
        return self.K @ _translation(BASELINES[cam])[:3]

    def rect_T_velo(self, cam: int) -> np.ndarray:
        """(4, 4) Velodyne -> rectified camera ``cam``: ``[I|b_c] R_rect_00 [R|T]_velo2cam``."""
        r_rect = np.eye(4)
        r_rect[:3, :3] = self.r_rect_00
        return _translation(BASELINES[cam]) @ r_rect @ self.cam0_T_velo


def make_calibration(height: int, width: int) -> Calibration:
    """KITTI-like calibration at ``height`` x ``width`` (intrinsics scaled from 1242x375)."""
    sx, sy = width / KITTI_WIDTH, height / KITTI_HEIGHT
    K = np.array([[KITTI_FOCAL * sx, 0.0, KITTI_CX * sx], [0.0, KITTI_FOCAL * sy, KITTI_CY * sy], [0.0, 0.0, 1.0]])
    cam0_T_velo = np.eye(4)
    cam0_T_velo[:3, :3] = _VELO_BASE_R @ rotation_from_rotvec(_VELO_ROTVEC)
    cam0_T_velo[:3, 3] = _VELO_T
    return Calibration(K, height, width, rotation_from_rotvec(_R_RECT_ROTVEC), cam0_T_velo)


def write_raw_calibration(date_dir: Path, calib: Calibration) -> None:
    """Write ``calib_cam_to_cam.txt``, ``calib_velo_to_cam.txt`` and ``calib_imu_to_velo.txt``.

    The unrectified cameras are given small orientation offsets ``R_0c`` and the rectifying rotations that
    undo them, ``R_rect_0c = R_rect_00 R_0c^T`` and ``T_0c = R_0c R_rect_00^T (b_c, 0, 0)``, so that every
    rectified camera c satisfies ``X_c = R_rect_00 X_cam0 + (b_c, 0, 0)`` as ``P_rect_0c`` states.
    """
    width_raw = int(round(calib.width * 1392 / KITTI_WIDTH))
    height_raw = int(round(calib.height * 512 / KITTI_HEIGHT))
    entries: dict[str, np.ndarray | str] = {"calib_time": _CALIB_TIME, "corner_dist": np.array([9.95e-02])}
    unrect_offsets = {
        0: (0.0, 0.0, 0.0), 1: (0.002, 0.001, -0.0015), 2: (-0.0012, 0.0021, 0.0008), 3: (0.0018, -0.0009, 0.0013)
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


def drive_trajectory(seed: int, drive: int, n_frames: int) -> np.ndarray:
    """Vehicle (Velodyne) poses of one drive: (n_frames, 4, 4) ``world <- velo`` transforms.

    Speed 0.8-1.2 m/frame (+-10 %), yaw a sum of two sinusoids (at most ~0.75 deg/frame of change), pitch
    and roll below 0.3 deg, a 1 cm bounce; the lateral position is centred on the right-hand lane (y = -1.75).

    Args:
        seed: generator seed.
        drive: 0-based drive (or sequence) index.
        n_frames: number of frames.
    """
    rng = np.random.default_rng([seed, drive, 1])
    frames = np.arange(n_frames, dtype=np.float64)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=6)

    def wave(amplitude: float, period: float, phase: float) -> np.ndarray:
        return amplitude * np.sin(2.0 * np.pi * frames / period + phase)

    yaw = np.deg2rad(wave(rng.uniform(1.0, 2.5), rng.uniform(50.0, 90.0), phases[0]))
    yaw += np.deg2rad(wave(rng.uniform(0.3, 1.0), rng.uniform(15.0, 25.0), phases[1]))
    pitch = np.deg2rad(wave(rng.uniform(0.1, 0.3), rng.uniform(8.0, 20.0), phases[2]))
    roll = np.deg2rad(wave(rng.uniform(0.05, 0.2), rng.uniform(8.0, 20.0), phases[3]))
    bounce = wave(0.01, rng.uniform(5.0, 12.0), phases[4])
    speed = rng.uniform(0.8, 1.2) * (1.0 + wave(0.1, rng.uniform(30.0, 60.0), phases[5]))
    steps_x = np.concatenate([[0.0], np.cumsum(speed[:-1] * np.cos(yaw[:-1]))])
    steps_y = np.concatenate([[0.0], np.cumsum(speed[:-1] * np.sin(yaw[:-1]))])
    steps_y += -1.75 - 0.5 * (steps_y.min() + steps_y.max())
    poses = np.tile(np.eye(4), (n_frames, 1, 1))
    for i in range(n_frames):
        cz, sz = np.cos(yaw[i]), np.sin(yaw[i])
        cy, sy = np.cos(pitch[i]), np.sin(pitch[i])
        cx, sx = np.cos(roll[i]), np.sin(roll[i])
        rot_z = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
        rot_y = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
        rot_x = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
        poses[i, :3, :3] = rot_z @ rot_y @ rot_x
        poses[i, :3, 3] = (steps_x[i], steps_y[i], VELO_HEIGHT + bounce[i])
    return poses


@dataclass(frozen=True)
class Scene:
    """Axis-aligned boxes standing on the ground plane z = 0, in world coordinates.

    Attributes:
        box_min, box_max: (M, 3) box corners.
        kind: (M,) material (building, car, pole, hedge).
        color: (M, 3) base albedo.
        params: (M, 5) facade parameters: window spacing, width, height, floor height, texture offset.
        sun: (3,) unit vector towards the sun.
        ground_offset: (2,) texture offset of the ground.
    """

    box_min: np.ndarray
    box_max: np.ndarray
    kind: np.ndarray
    color: np.ndarray
    params: np.ndarray
    sun: np.ndarray
    ground_offset: np.ndarray


def build_scene(seed: int, drive: int, x_min: float, x_max: float) -> Scene:
    """Lay out a street along world x over ``[x_min, x_max]`` closed by walls (so only the sky is unbounded).

    Buildings stand 6.5-15 m from the street axis on both sides, parked cars at 3.7-5.5 m, poles with a lamp
    arm at 5.85 m and hedges in the gaps between buildings.
    """
    rng = np.random.default_rng([seed, drive, 2])
    boxes: list[tuple[tuple[float, ...], tuple[float, ...], int, tuple[float, ...], tuple[float, ...]]] = []
    palette = np.array(
        [[0.62, 0.34, 0.26], [0.78, 0.72, 0.60], [0.55, 0.56, 0.58], [0.85, 0.80, 0.70], [0.45, 0.30, 0.22],
         [0.70, 0.62, 0.48], [0.60, 0.66, 0.70], [0.80, 0.55, 0.40]]
    )

    def facade_params() -> tuple[float, ...]:
        return (rng.uniform(2.2, 3.5), rng.uniform(0.9, 1.5), rng.uniform(1.2, 1.8), rng.uniform(2.8, 3.6),
                rng.uniform(0.0, 200.0))

    def facade_color() -> tuple[float, ...]:
        base = palette[rng.integers(len(palette))] * rng.uniform(0.85, 1.1, size=3)
        return tuple(np.clip(base, 0.05, 0.95))

    for side in (1.0, -1.0):
        x = x_min
        while x < x_max:
            length = rng.uniform(8.0, 25.0)
            near, depth, height = rng.uniform(6.5, 15.0), rng.uniform(6.0, 12.0), rng.uniform(6.0, 20.0)
            y0, y1 = sorted((side * near, side * (near + depth)))
            boxes.append(((x, y0, 0.0), (x + length, y1, height), _BUILDING, facade_color(), facade_params()))
            x += length
            if rng.random() < 0.6:
                gap = rng.uniform(2.0, 8.0)
                if rng.random() < 0.6:
                    y0, y1 = sorted((side * 6.0, side * 6.8))
                    green = (rng.uniform(0.12, 0.22), rng.uniform(0.28, 0.40), rng.uniform(0.08, 0.16))
                    boxes.append(((x + 0.3, y0, 0.0), (x + gap - 0.3, y1, rng.uniform(0.8, 1.3)), _HEDGE, green,
                                  (0.0, 0.0, 0.0, 0.0, rng.uniform(0.0, 200.0))))
                x += gap
        x = x_min + rng.uniform(0.0, 5.0)
        while x < x_max:
            length = rng.uniform(3.8, 4.8)
            if rng.random() < 0.6:
                y0, y1 = sorted((side * 3.7, side * 5.5))
                paint = tuple(np.clip(rng.uniform(0.05, 0.9, size=3) ** 1.2, 0.03, 0.95))
                boxes.append(((x, y0, 0.0), (x + length, y1, rng.uniform(1.35, 1.7)), _CAR, paint,
                              (0.0, 0.0, 0.0, 0.0, rng.uniform(0.0, 200.0))))
            x += length + rng.uniform(1.0, 7.0)
        x = x_min + rng.uniform(0.0, 10.0)
        while x < x_max:
            height = rng.uniform(4.0, 7.0)
            y0, y1 = sorted((side * 5.77, side * 5.93))
            grey = (0.42, 0.43, 0.46)
            offset = (0.0, 0.0, 0.0, 0.0, rng.uniform(0.0, 200.0))
            boxes.append(((x, y0, 0.0), (x + 0.16, y1, height), _POLE, grey, offset))
            y0, y1 = sorted((side * 4.3, side * 5.77))
            boxes.append(((x, y0, height - 0.12), (x + 0.16, y1, height), _POLE, grey, offset))
            x += rng.uniform(12.0, 25.0)
    wall_y, wall_height = 32.0, 25.0
    for side in (1.0, -1.0):
        y0, y1 = sorted((side * wall_y, side * (wall_y + 2.0)))
        boxes.append(
            ((x_min - 2.0, y0, 0.0), (x_max + 2.0, y1, wall_height), _BUILDING, facade_color(), facade_params())
        )
    for x0 in (x_min - 2.0, x_max):
        boxes.append(((x0, -wall_y, 0.0), (x0 + 2.0, wall_y, wall_height), _BUILDING, facade_color(), facade_params()))
    elevation, azimuth = np.deg2rad(rng.uniform(35.0, 60.0)), rng.uniform(0.0, 2.0 * np.pi)
    sun = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    return Scene(
        box_min=np.array([b[0] for b in boxes], dtype=np.float64),
        box_max=np.array([b[1] for b in boxes], dtype=np.float64),
        kind=np.array([b[2] for b in boxes], dtype=np.int64),
        color=np.array([b[3] for b in boxes], dtype=np.float64),
        params=np.array([b[4] for b in boxes], dtype=np.float64),
        sun=sun,
        ground_offset=rng.uniform(0.0, 200.0, size=2),
    )


@functools.lru_cache(maxsize=8)
def _drive(seed: int, drive: int, n_frames: int) -> tuple[np.ndarray, Scene]:
    """Trajectory and scene of a drive, cached per process (workers rebuild them from three integers)."""
    poses = drive_trajectory(seed, drive, n_frames)
    x = poses[:, 0, 3]
    return poses, build_scene(seed, drive, float(x.min()) - 40.0, float(x.max()) + 150.0)


# ----------------------------------------------------------------------------------------------- textures


@functools.lru_cache(maxsize=1)
def _noise_table() -> np.ndarray:
    return np.random.default_rng(20200514).random(_NOISE_SIZE * _NOISE_SIZE).astype(np.float32)


def _value_noise(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Smooth lattice noise in [0, 1] with unit cell size, periodic over 256 cells."""
    table = _noise_table()
    x_floor, y_floor = np.floor(x), np.floor(y)
    fx, fy = x - x_floor, y - y_floor
    fx = fx * fx * (3.0 - 2.0 * fx)
    fy = fy * fy * (3.0 - 2.0 * fy)
    ix = x_floor.astype(np.int64) & (_NOISE_SIZE - 1)
    iy = y_floor.astype(np.int64) & (_NOISE_SIZE - 1)
    ix1 = (ix + 1) & (_NOISE_SIZE - 1)
    row0, row1 = iy * _NOISE_SIZE, ((iy + 1) & (_NOISE_SIZE - 1)) * _NOISE_SIZE
    a, b, c, d = table[row0 + ix], table[row0 + ix1], table[row1 + ix], table[row1 + ix1]
    return a + (b - a) * fx + (c - a) * fy + (a - b - c + d) * fx * fy


def _band_weight(wavelength: float, footprint: np.ndarray) -> np.ndarray:
    """1 where a pattern of this wavelength spans >= 4 footprints, 0 at <= 2 (it would alias)."""
    return np.clip(wavelength / footprint * 0.5 - 1.0, 0.0, 1.0)


def _fbm(
    u: np.ndarray, v: np.ndarray, wavelengths: tuple[float, ...], footprint: np.ndarray, offset: np.ndarray | float
) -> np.ndarray:
    """Band-limited fractal noise, zero mean, roughly in [-0.5, 0.5]; octave k has amplitude ~ wavelength^0.5."""
    total = np.zeros_like(u)
    norm = 0.0
    for k, wavelength in enumerate(wavelengths):
        amplitude = wavelength**0.5
        shift = offset + 37.17 * k
        noise = _value_noise(u / wavelength + shift, v / wavelength - 0.61 * shift) - 0.5
        total += amplitude * _band_weight(wavelength, footprint) * noise
        norm += amplitude
    return total * (2.0 / norm)


def _frac(x: np.ndarray) -> np.ndarray:
    return x - np.floor(x)


def _ground_albedo(x: np.ndarray, y: np.ndarray, footprint: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Asphalt with lane markings, kerb, tiled sidewalk, then gravel/grass; (N,) coords -> (N, 3)."""
    ay = np.abs(y)
    coarse = _fbm(x, y, (12.0, 5.0, 2.0), footprint, offset[0])
    fine = _fbm(x, y, (0.8, 0.3, 0.12, 0.05, 0.02), footprint, offset[1])
    albedo = np.empty(x.shape + (3,), dtype=np.float64)
    grey = 0.30 * (1.0 + 0.8 * coarse + 0.6 * fine)
    albedo[:] = grey[:, None] * np.array([1.0, 1.0, 1.04])
    strip = (ay > _LANE_EDGE) & (ay < _ROAD_HALF)
    albedo[strip] *= 0.85
    dash = (np.abs(y) < 0.075) & (_frac(x / 9.0) < 1.0 / 3.0)
    edge = np.abs(ay - _LANE_EDGE) < 0.06
    bays = strip & (_frac(x / 6.0) < 0.02)
    marking = dash | edge | bays
    albedo[marking] = (0.82 * (1.0 + 0.15 * fine[marking]))[:, None]
    kerb = (ay >= _ROAD_HALF) & (ay < _KERB)
    albedo[kerb] = (0.62 * (1.0 + 0.3 * fine[kerb]))[:, None]
    walk = (ay >= _KERB) & (ay < _SIDEWALK)
    tile_weight = _band_weight(0.6, footprint[walk])
    joint = (_frac(x[walk] / 0.6) < 0.06) | (_frac(y[walk] / 0.6) < 0.06)
    tile = 0.55 * (1.0 + 0.5 * coarse[walk] + 0.4 * fine[walk]) * (1.0 - 0.3 * joint * tile_weight)
    albedo[walk] = tile[:, None] * np.array([1.0, 0.97, 0.92])
    yard = ay >= _SIDEWALK
    mix = np.clip(0.5 + 1.5 * coarse[yard], 0.0, 1.0)[:, None]
    grass, gravel = np.array([0.20, 0.34, 0.12]), np.array([0.45, 0.40, 0.32])
    albedo[yard] = (grass * mix + gravel * (1.0 - mix)) * (1.0 + 0.8 * fine[yard])[:, None]
    return albedo


def _facade_albedo(
    s: np.ndarray, z: np.ndarray, s_local: np.ndarray, z_local: np.ndarray, length: np.ndarray,
    color: np.ndarray, params: np.ndarray, footprint: np.ndarray,
) -> np.ndarray:
    """Brick wall with a window grid per floor; all (N,) arrays except color (N, 3) and params (N, 5)."""
    spacing, win_width, win_height, floor_height, offset = params.T
    wall = color * (1.0 + 0.5 * _fbm(s, z, (6.0, 2.0, 0.7, 0.25, 0.09, 0.035), footprint, offset))[:, None]
    row = np.floor(z / 0.3)
    mortar = (_frac(z / 0.3) < 0.12) | (_frac((s + 0.3 * (row % 2)) / 0.6) < 0.06)
    brick_weight = _band_weight(0.3, footprint)
    wall *= (1.0 + np.where(mortar, 0.35, -0.05) * brick_weight)[:, None]
    floor = np.floor(z_local / floor_height)
    z_in_floor = z_local - floor * floor_height
    ground_floor = floor == 0
    width = np.where(ground_floor, 1.8 * win_width, win_width)
    bottom = np.where(ground_floor, 0.6, 0.9)
    top = np.where(ground_floor, 2.5, 0.9 + win_height)
    across = np.abs(np.mod(s_local, spacing) - 0.5 * spacing)
    inside_wall = (s_local > 0.8) & (s_local < length - 0.8)
    frame = inside_wall & (across < 0.5 * width + 0.1) & (z_in_floor > bottom - 0.1) & (z_in_floor < top + 0.1)
    glass = inside_wall & (across < 0.5 * width) & (z_in_floor > bottom) & (z_in_floor < top)
    albedo = wall
    albedo[frame] = 0.78 * (1.0 + 0.1 * _fbm(s[frame], z[frame], (0.5, 0.1), footprint[frame], 3.0))[:, None]
    reflection = _fbm(s[glass], z[glass], (3.0, 1.0, 0.3, 0.1), footprint[glass], offset[glass] + 11.0)
    albedo[glass] = np.array([0.10, 0.13, 0.20]) * (1.0 + 1.5 * reflection)[:, None]
    return albedo


def _box_albedo(
    scene: Scene, box: np.ndarray, axis: np.ndarray, points: np.ndarray, footprint: np.ndarray
) -> np.ndarray:
    """Albedo (N, 3) of hit points (N, 3) on boxes ``box`` (N,) through faces normal to ``axis`` (N,)."""
    kind = scene.kind[box]
    color, params = scene.color[box], scene.params[box]
    lo, hi = scene.box_min[box], scene.box_max[box]
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    # texture coordinates (s along the face, t up the face); roofs use (x, y)
    s = np.where(axis == 0, y, x)
    t = np.where(axis == 2, y, z)
    s_axis = np.where(axis == 0, 1, 0)
    s_lo = np.take_along_axis(lo, s_axis[:, None], 1)[:, 0]
    s_hi = np.take_along_axis(hi, s_axis[:, None], 1)[:, 0]
    s_local, z_local = s - s_lo, z - lo[:, 2]
    offset = params[:, 4]
    albedo = np.empty_like(points)
    vertical = axis != 2

    mask = (kind == _BUILDING) & vertical
    albedo[mask] = _facade_albedo(s[mask], z[mask], s_local[mask], z_local[mask], (s_hi - s_lo)[mask],
                                  color[mask], params[mask], footprint[mask])
    mask = (kind == _BUILDING) & ~vertical
    roof = 0.28 * (1.0 + 0.6 * _fbm(s[mask], t[mask], (4.0, 1.0, 0.3, 0.1), footprint[mask], offset[mask]))
    albedo[mask] = roof[:, None]

    mask = kind == _CAR
    dirt = _fbm(s[mask], t[mask], (1.0, 0.3, 0.1, 0.04), footprint[mask], offset[mask])
    paint = color[mask] * (1.0 + 0.25 * dirt)[:, None]
    zl, sl, length = z_local[mask], s_local[mask], (s_hi - s_lo)[mask]
    glass = vertical[mask] & (zl > 0.85) & (zl < 1.35) & (sl > 0.3) & (sl < length - 0.3)
    tyres = vertical[mask] & (zl < 0.3)
    reflection = _fbm(sl[glass], zl[glass], (0.8, 0.25), footprint[mask][glass], 5.0)
    paint[glass] = np.array([0.08, 0.10, 0.13]) * (1.0 + 1.2 * reflection)[:, None]
    paint[tyres] = 0.07
    albedo[mask] = paint

    mask = kind == _POLE
    stripes = (_frac(t[mask] / 1.5) < 0.12) & vertical[mask]
    metal = 0.45 * (1.0 + 0.3 * _fbm(s[mask], t[mask], (0.5, 0.15, 0.05), footprint[mask], offset[mask]))
    albedo[mask] = np.where(stripes, 0.85, metal)[:, None] * np.array([1.0, 1.0, 1.03])

    mask = kind == _HEDGE
    wavelengths = (0.8, 0.3, 0.12, 0.05, 0.02)
    leaves = 1.0 + 1.2 * _fbm(s[mask] + t[mask] * 0.3, t[mask], wavelengths, footprint[mask], offset[mask])
    albedo[mask] = color[mask] * leaves[:, None]
    return albedo


def _sky_color(directions: np.ndarray) -> np.ndarray:
    """Sky radiance (N, 3) from world directions (N, 3): a gradient with clouds, depending on direction only."""
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    elevation = np.arcsin(np.clip(unit[:, 2], -1.0, 1.0))
    azimuth = np.arctan2(unit[:, 1], unit[:, 0])
    height = np.sqrt(np.clip(np.sin(elevation), 0.0, 1.0))[:, None]
    horizon, zenith = np.array([0.80, 0.85, 0.92]), np.array([0.33, 0.53, 0.86])
    sky = horizon + (zenith - horizon) * height
    footprint = np.full(len(unit), 0.01)
    clouds = np.clip(_fbm(azimuth * 8.0, elevation * 16.0, (3.0, 1.0, 0.3), footprint, 50.0) * 2.0 + 0.2, 0.0, 1.0)
    return sky + (0.95 - sky) * clouds[:, None] * 0.8


def _shade(scene: Scene, normals: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """Lambertian factor (N,) for unit normals (N, 3): ambient + sun, darker at the foot of walls."""
    diffuse = np.clip(normals @ scene.sun, 0.0, None)
    ambient = 0.42 + 0.08 * normals[:, 2]
    occlusion = 1.0 - 0.25 * np.exp(-np.clip(heights, 0.0, None) / 0.6) * (np.abs(normals[:, 2]) < 0.5)
    return (ambient + 0.6 * diffuse) * occlusion


# ------------------------------------------------------------------------------------------- ray casting

_BOX_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]])
_CORNER_SELECT = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=bool)


def _box_pixel_bounds(
    lo: np.ndarray, hi: np.ndarray, cam_T_world: np.ndarray, K: np.ndarray, near: float = 0.05
) -> tuple[float, float, float, float] | None:
    """Pixel bounding rectangle (u0, u1, v0, v1) of a box's part in front of the camera, None if behind.

    The box is clipped by the plane z_cam = near: the corners in front plus the points where the 12 edges
    cross the plane bound its visible part, and the projection of a convex body is the hull of its vertices.
    """
    corners = np.where(_CORNER_SELECT, hi, lo)
    cam = corners @ cam_T_world[:3, :3].T + cam_T_world[:3, 3]
    depth = cam[:, 2]
    points = [cam[depth >= near]]
    a, b = cam[_BOX_EDGES[:, 0]], cam[_BOX_EDGES[:, 1]]
    crossing = (a[:, 2] - near) * (b[:, 2] - near) < 0
    if crossing.any():
        a, b = a[crossing], b[crossing]
        alpha = (near - a[:, 2]) / (b[:, 2] - a[:, 2])
        points.append(a + alpha[:, None] * (b - a))
    visible = np.concatenate(points)
    if len(visible) == 0:
        return None
    u = K[0, 0] * visible[:, 0] / visible[:, 2] + K[0, 2]
    v = K[1, 1] * visible[:, 1] / visible[:, 2] + K[1, 2]
    return float(u.min()), float(u.max()), float(v.min()), float(v.max())


def _cast(
    scene: Scene,
    origin: np.ndarray,
    directions: np.ndarray,
    boxes: list[tuple[int, slice, slice]],
    ground: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest intersection of rays ``origin + t d`` (t > 0) with the ground plane and boxes.

    Args:
        origin: (3,) common ray origin (world).
        directions: (3, H, W) ray directions (world, not necessarily unit).
        boxes: ``(box index, row slice, column slice)``: the rays each box may hit (screen-space culling).

    Returns:
        t (H, W), inf where nothing is hit; box index (H, W), -1 for the ground and -2 for nothing;
        axis (H, W) of the face normal (2 for the ground).
    """
    shape = directions.shape[1:]
    t_best = np.full(shape, np.inf)
    hit_box = np.full(shape, -2, dtype=np.int64)
    hit_axis = np.full(shape, 2, dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        if ground:
            t_ground = -origin[2] / directions[2]
            on_ground = (directions[2] < 0) & (t_ground > 0)
            t_best[on_ground] = t_ground[on_ground]
            hit_box[on_ground] = -1
        inverse = 1.0 / directions
        for index, rows, cols in boxes:
            lo, hi = scene.box_min[index], scene.box_max[index]
            t_enter = []
            t_exit = None
            for axis in range(3):
                inv = inverse[axis, rows, cols]
                t1 = (lo[axis] - origin[axis]) * inv
                t2 = (hi[axis] - origin[axis]) * inv
                near = np.minimum(t1, t2)
                far = np.maximum(t1, t2)
                t_enter.append(near)
                t_exit = far if t_exit is None else np.minimum(t_exit, far)
            entry = np.maximum(np.maximum(t_enter[0], t_enter[1]), t_enter[2])
            current = t_best[rows, cols]
            hit = (entry <= t_exit) & (entry > 1e-6) & (entry < current)
            if not hit.any():
                continue
            axis_of_entry = np.where(
                (t_enter[0] >= t_enter[1]) & (t_enter[0] >= t_enter[2]), 0, np.where(t_enter[1] >= t_enter[2], 1, 2)
            )
            t_best[rows, cols] = np.where(hit, entry, current)
            hit_box[rows, cols] = np.where(hit, index, hit_box[rows, cols])
            hit_axis[rows, cols] = np.where(hit, axis_of_entry, hit_axis[rows, cols])
    return t_best, hit_box, hit_axis


def _surface_color(
    scene: Scene, points: np.ndarray, directions: np.ndarray, box: np.ndarray, axis: np.ndarray, footprint: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Shaded colour and albedo (N, 3) of hit points (N, 3) seen along ``directions`` (N, 3)."""
    albedo = np.empty_like(points)
    normals = np.zeros_like(points)
    rows = np.arange(len(points))
    normals[rows, axis] = -np.sign(directions[rows, axis])
    on_ground = box == -1
    albedo[on_ground] = _ground_albedo(
        points[on_ground, 0], points[on_ground, 1], footprint[on_ground], scene.ground_offset
    )
    on_box = ~on_ground
    albedo[on_box] = _box_albedo(scene, box[on_box], axis[on_box], points[on_box], footprint[on_box])
    albedo = np.clip(albedo, 0.0, 1.0)
    return albedo * _shade(scene, normals, points[:, 2])[:, None], albedo


def _camera_boxes(
    scene: Scene, world_T_cam: np.ndarray, K: np.ndarray, u: np.ndarray, v: np.ndarray
) -> list[tuple[int, slice, slice]]:
    """Screen-space culling: for each box in view, the rows/columns of the ray grid (coords u, v) it covers."""
    out = []
    cam_T_world = np.linalg.inv(world_T_cam)
    for index in range(len(scene.kind)):
        bounds = _box_pixel_bounds(scene.box_min[index], scene.box_max[index], cam_T_world, K)
        if bounds is None:
            continue
        u0, u1, v0, v1 = bounds
        c0, c1 = np.searchsorted(u, u0 - 1.0), np.searchsorted(u, u1 + 1.0, side="right")
        r0, r1 = np.searchsorted(v, v0 - 1.0), np.searchsorted(v, v1 + 1.0, side="right")
        if c0 < c1 and r0 < r1:
            out.append((index, slice(r0, r1), slice(c0, c1)))
    return out


def _pixel_rays(world_T_cam: np.ndarray, K: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(3, len(v), len(u)) world directions of pixel coordinates u (columns) and v (rows), camera z = 1."""
    x = ((u - K[0, 2]) / K[0, 0])[None, :]
    y = ((v - K[1, 2]) / K[1, 1])[:, None]
    r = world_T_cam[:3, :3]
    return np.stack([r[i, 0] * x + r[i, 1] * y + r[i, 2] for i in range(3)])


def render_view(
    scene: Scene, world_T_cam: np.ndarray, K: np.ndarray, height: int, width: int, supersample: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Render a pinhole camera (x right, y down, z forward; pixel centres at integer coordinates).

    Args:
        scene: the street.
        world_T_cam: (4, 4) camera -> world.
        K: (3, 3) intrinsics.
        height, width: image size.
        supersample: colour samples per pixel along each axis, averaged (box filter).

    Returns:
        rgb (height, width, 3) uint8 and depth (height, width) float32: camera z at the pixel centre,
        ``SKY_DEPTH`` (0) where the ray escapes to the sky.
    """
    origin = world_T_cam[:3, 3]
    # depth: one ray through each pixel centre
    u, v = np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64)
    rays = _pixel_rays(world_T_cam, K, u, v)
    t, _, _ = _cast(scene, origin, rays, _camera_boxes(scene, world_T_cam, K, u, v))
    depth = np.where(np.isfinite(t), t, SKY_DEPTH).astype(np.float32)
    # colour: supersample x supersample rays per pixel, sub-pixel offsets symmetric about the centre
    u = (np.arange(width * supersample) + 0.5) / supersample - 0.5
    v = (np.arange(height * supersample) + 0.5) / supersample - 0.5
    rays = _pixel_rays(world_T_cam, K, u, v)
    t, box, axis = _cast(scene, origin, rays, _camera_boxes(scene, world_T_cam, K, u, v))
    directions = rays.reshape(3, -1).T
    t, box, axis = t.reshape(-1), box.reshape(-1), axis.reshape(-1)
    color = np.empty_like(directions)
    hit = box > -2
    sample_angle = 1.0 / (supersample * np.sqrt(K[0, 0] * K[1, 1]))
    dir_hit = directions[hit]
    norm = np.linalg.norm(dir_hit, axis=1)
    cosine = np.abs(dir_hit[np.arange(len(dir_hit)), axis[hit]]) / norm
    footprint = t[hit] * norm * sample_angle / np.maximum(cosine, 0.05)
    points = origin + t[hit, None] * dir_hit
    color[hit], _ = _surface_color(scene, points, dir_hit, box[hit], axis[hit], footprint)
    color[~hit] = _sky_color(directions[~hit])
    color = color.reshape(height, supersample, width, supersample, 3).mean(axis=(1, 3))
    rgb = np.round(np.clip(color, 0.0, 1.0) * 255.0).astype(np.uint8)
    return rgb, depth


def _velodyne_boxes(scene: Scene, world_T_velo: np.ndarray, n_columns: int) -> list[tuple[int, slice, slice]]:
    """Azimuth culling: for each box within range, the scan columns (azimuth 0..360 deg) it may cover.

    The azimuth interval of a box's footprint seen from outside it is spanned by its four corners; 2 deg
    of margin absorb the tilt of the scanner (pitch and roll shift a beam's azimuth by < 0.2 deg).
    """
    origin = world_T_velo[:3, 3]
    heading = np.arctan2(world_T_velo[1, 0], world_T_velo[0, 0])
    gap = np.maximum(np.maximum(scene.box_min[:, :2] - origin[:2], origin[:2] - scene.box_max[:, :2]), 0.0)
    distance = np.hypot(gap[:, 0], gap[:, 1])
    step = 2.0 * np.pi / n_columns
    margin = np.deg2rad(2.0)
    everything = slice(None)
    out = []
    for index in np.flatnonzero(distance < VELO_MAX_RANGE):
        if distance[index] == 0.0:  # the scanner stands over this box's footprint (under a lamp arm)
            out.append((int(index), everything, everything))
            continue
        lo, hi = scene.box_min[index], scene.box_max[index]
        corners_x = np.array([lo[0], hi[0], lo[0], hi[0]]) - origin[0]
        corners_y = np.array([lo[1], lo[1], hi[1], hi[1]]) - origin[1]
        centre = np.arctan2(corners_y.mean(), corners_x.mean())
        delta = np.angle(np.exp(1j * (np.arctan2(corners_y, corners_x) - centre)))
        start = centre - heading + delta.min() - margin
        c0 = int(np.floor(start / step))
        c1 = int(np.ceil((centre - heading + delta.max() + margin) / step)) + 1
        c0, c1 = c0 % n_columns, c0 % n_columns + (c1 - c0)
        if c1 - c0 >= n_columns:
            out.append((int(index), everything, everything))
        elif c1 <= n_columns:
            out.append((int(index), everything, slice(c0, c1)))
        else:
            out.append((int(index), everything, slice(c0, n_columns)))
            out.append((int(index), everything, slice(0, c1 - n_columns)))
    return out


def scan_velodyne(scene: Scene, world_T_velo: np.ndarray) -> np.ndarray:
    """Simulated 64-beam scan from the Velodyne origin: (N, 4) float32 x, y, z (Velodyne frame), reflectance.

    Beams at elevations from +2 to -24.8 deg, azimuth steps of 0.4 deg over 360 deg, returns within
    ``VELO_MAX_RANGE``; reflectance is the surface albedo (mean over RGB).
    """
    elevation = np.deg2rad(np.linspace(2.0, -24.8, 64))[:, None]
    azimuth = np.deg2rad(np.arange(0.0, 360.0, 0.4))[None, :]
    up = np.broadcast_to(np.sin(elevation), (elevation.shape[0], azimuth.shape[1]))
    local = np.stack([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), up])
    rot = world_T_velo[:3, :3]
    world = np.einsum("ij,jhw->ihw", rot, local)
    origin = world_T_velo[:3, 3]
    t, box, axis = _cast(scene, origin, world, _velodyne_boxes(scene, world_T_velo, azimuth.shape[1]))
    keep = (box > -2) & (t <= VELO_MAX_RANGE)
    directions = world.reshape(3, -1).T[keep.reshape(-1)]
    t_keep, box_keep, axis_keep = t[keep], box[keep], axis[keep]
    points_world = origin + t_keep[:, None] * directions
    footprint = t_keep * np.deg2rad(0.4)
    _, albedo = _surface_color(scene, points_world, directions, box_keep, axis_keep, footprint)
    points_velo = t_keep[:, None] * local.reshape(3, -1).T[keep.reshape(-1)]
    return np.concatenate([points_velo, albedo.mean(axis=1, keepdims=True)], axis=1).astype(np.float32)


# -------------------------------------------------------------------------------------------- generation


@dataclass(frozen=True)
class _FrameTask:
    """Everything a worker needs to render and write one frame (small, picklable)."""

    seed: int
    drive: int
    n_frames: int
    frame: int
    height: int
    width: int
    images: tuple[str, str]  # camera 2, camera 3
    depths: tuple[str, str]
    velodyne: str | None


def camera_world_poses(seed: int, drive: int, n_frames: int, calib: Calibration, cam: int) -> np.ndarray:
    """(N, 4, 4) ``world <- rectified camera cam`` at each frame of a drive."""
    world_T_velo, _ = _drive(seed, drive, n_frames)
    return world_T_velo @ np.linalg.inv(calib.rect_T_velo(cam))


def relative_poses(world_T_cam: np.ndarray) -> np.ndarray:
    """(N, 4, 4) camera pose at each frame in the coordinates of the same camera at frame 0."""
    poses = np.linalg.inv(world_T_cam[0]) @ world_T_cam
    poses[0] = np.eye(4)  # exactly, not up to rounding
    return poses


def _render_frame(task: _FrameTask) -> None:
    world_T_velo, scene = _drive(task.seed, task.drive, task.n_frames)
    calib = make_calibration(task.height, task.width)
    for cam, image_path, depth_path in zip((2, 3), task.images, task.depths):
        world_T_cam = world_T_velo[task.frame] @ np.linalg.inv(calib.rect_T_velo(cam))
        rgb, depth = render_view(scene, world_T_cam, calib.K, task.height, task.width)
        if not cv2.imwrite(image_path, np.ascontiguousarray(rgb[:, :, ::-1])):
            raise OSError(f"could not write image {image_path}")
        np.save(depth_path, depth)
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


def _check_arguments(height: int, width: int, count_name: str, count: int, n_frames: int, workers: int) -> None:
    """Sizes >= 16, at least 2 drives (one is the test split) and 5 frames (the splits need +-2 neighbours)."""
    checks = (("height", height, 16), ("width", width, 16), (count_name, count, 2),
              ("n_frames", n_frames, 2 * SPLIT_MARGIN + 1), ("workers", workers, 1))
    for name, value, low in checks:
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
            raise SyntheticDataError(f"{name} must be an integer, got {value!r}")
        if value < low:
            raise SyntheticDataError(f"{name} must be >= {low}, got {value}")
    if height > 4096 or width > 8192:
        raise SyntheticDataError(f"image size {height}x{width} is too large (at most 4096x8192)")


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


def _timestamp_lines(drive: int, n_frames: int) -> list[str]:
    start = dt.datetime(2011, 9, 26, 13, 2, 25) + dt.timedelta(minutes=7 * drive)
    lines = []
    for frame in range(n_frames):
        nanoseconds = 964389445 + frame * (1_000_000_000 // FPS)
        stamp = start + dt.timedelta(seconds=nanoseconds // 1_000_000_000)
        lines.append(f"{stamp:%Y-%m-%d %H:%M:%S}.{nanoseconds % 1_000_000_000:09d}")
    return lines


def _write_poses(path: Path, poses: np.ndarray) -> None:
    np.savetxt(path, poses[:, :3, :].reshape(len(poses), 12), fmt="%.9e")


def _split_frames(
    rng: np.random.Generator, folders: list[str], n_frames: int, digits: int, val_fraction: float = 0.2
) -> tuple[list[str], list[str]]:
    """Train/val lines: every frame with both neighbours at +-2, one random side each, ~20 % to val."""
    train, val = [], []
    for folder in folders:
        for frame in range(SPLIT_MARGIN, n_frames - SPLIT_MARGIN):
            line = f"{folder} {frame:0{digits}d} {'l' if rng.random() < 0.5 else 'r'}"
            (val if rng.random() < val_fraction else train).append(line)
    if not val:
        val.append(train.pop())
    return train, val


def _write_meta(out: Path, meta: dict[str, object], complete: bool) -> None:
    """``synthetic_gt/meta.json``, written first (it marks the folder as this generator's, for ``overwrite``)
    with ``complete: false`` and rewritten with ``complete: true`` once every frame is on disk."""
    meta = {**meta, "complete": complete, "sky_depth": SKY_DEPTH,
            "depth": "z of the rectified colour camera at pixel centres (metres, float32); 0 = sky"}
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
) -> Path:
    """The body of :func:`generate_raw` (``kind="raw"``, ``count`` drives) and :func:`generate_odom`
    (``kind="odom"``, ``count`` sequences).

    The two trees differ only in their folder and file names and in the files beside the images (raw: the
    date folder's calibration, per-camera timestamps and Velodyne scans; odometry: per-sequence calib.txt,
    times.txt and camera-0 poses); the ground truth, the frame tasks, the splits and meta.json are written
    alike. Drive ``k`` is rendered from ``(seed, k)`` in both, so odometry sequence ``k`` shows raw drive
    ``k + 1``.
    """
    raw = kind == "raw"
    count_name = "n_drives" if raw else "n_sequences"
    _check_arguments(height, width, count_name, count, n_frames, workers)
    out = _prepare_out(out, overwrite)
    if raw:
        names = [f"{DATE}/{DATE}_drive_{drive + 1:04d}_sync" for drive in range(count)]
        listing = {"folders": names, "test_folder": names[-1]}
    else:
        names = [f"{sequence:02d}" for sequence in range(count)]
        listing = {"sequences": names, "test_sequence": names[-1]}
    meta = {"kind": kind, "height": height, "width": width, count_name: count, "n_frames": n_frames, "seed": seed,
            **listing}
    _write_meta(out, meta, complete=False)
    calib = make_calibration(height, width)
    if raw:
        (out / DATE).mkdir()
        write_raw_calibration(out / DATE, calib)
    # Camera folder suffix and frame-name width (read back by _camera_suffix and _gt_folder).
    suffixes = {cam: f"0{cam}" if raw else f"{cam}" for cam in (2, 3)}
    digits = 10 if raw else 6
    tasks = []
    for drive, name in enumerate(names):
        gt_dir = out / "synthetic_gt" / name
        if raw:
            drive_dir = out / name
            image_dirs = {cam: drive_dir / f"image_{suffixes[cam]}" / "data" for cam in (2, 3)}
            velodyne_dir: Path | None = drive_dir / "velodyne_points" / "data"
            stamps = "\n".join(_timestamp_lines(drive, n_frames)) + "\n"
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
            poses = relative_poses(camera_world_poses(seed, drive, n_frames, calib, cam))
            _write_poses(gt_dir / f"poses_{suffixes[cam]}.txt", poses)
        for frame in range(n_frames):
            stem = f"{frame:0{digits}d}"
            tasks.append(
                _FrameTask(
                    seed, drive, n_frames, frame, height, width,
                    images=tuple(str(image_dirs[cam] / f"{stem}.png") for cam in (2, 3)),
                    depths=tuple(str(gt_dir / f"depth_{suffixes[cam]}" / f"{stem}.npy") for cam in (2, 3)),
                    velodyne=None if velodyne_dir is None else str(velodyne_dir / f"{stem}.bin"),
                )
            )
    if raw:
        # Split lines name raw frames by folder and 10-digit frame; the test split is the last drive's middle.
        rng, split_folders, split_digits = np.random.default_rng([seed, 3]), names[:-1], 10
        test_file = "test_files.txt"
        test = [f"{names[-1]} {frame:010d} l" for frame in range(SPLIT_MARGIN, n_frames - SPLIT_MARGIN)]
    else:
        # Odometry lines name the sequence and frame as plain numbers; the test split is every frame.
        rng, split_folders, split_digits = np.random.default_rng([seed, 4]), [str(int(n)) for n in names[:-1]], 1
        test_file = f"test_files_{names[-1]}.txt"
        test = [f"{int(names[-1])} {frame} l" for frame in range(n_frames)]
    train, val = _split_frames(rng, split_folders, n_frames, split_digits)
    splits = out / "splits"
    splits.mkdir()
    for file_name, lines in (("train_files.txt", train), ("val_files.txt", val), (test_file, test)):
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
) -> Path:
    """Write a synthetic KITTI raw tree (see the module docstring) and return its root.

    Args:
        out: root folder; must be absent or empty unless ``overwrite`` (which only replaces an earlier output
            of this generator).
        height, width: rectified image size (>= 16).
        n_drives: drives ``2011_09_26_drive_0001_sync``...; the last one is the test split (>= 2).
        n_frames: frames per drive (>= 5, so that the splits have frames with neighbours at +-2).
        seed: scene and trajectory seed; the same seed gives identical files.
        workers: processes rendering frames in parallel.
        progress: show a tqdm progress bar.
    """
    return _generate("raw", out, height, width, n_drives, n_frames, seed, workers, progress, overwrite)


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
) -> Path:
    """Write a synthetic KITTI odometry tree (see the module docstring) and return its root.

    Args:
        out: root folder; must be absent or empty unless ``overwrite``.
        height, width: rectified image size (>= 16).
        n_sequences: sequences ``00``, ``01``...; the last one is the test sequence (>= 2).
        n_frames: frames per sequence (>= 5).
        seed: scene and trajectory seed.
        workers: processes rendering frames in parallel.
        progress: show a tqdm progress bar.
    """
    return _generate("odom", out, height, width, n_sequences, n_frames, seed, workers, progress, overwrite)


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


# --------------------------------------------------------------------------------------------------- CLI


def main(argv: list[str] | None = None) -> int:
    """Command line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m plgin_train.data.synthetic", description=__doc__.split("\n")[0])
    parser.add_argument("kind", choices=("raw", "odom"), help="KITTI raw or odometry layout")
    parser.add_argument("--out", required=True, help="output folder (absent or empty)")
    parser.add_argument("--height", type=int, default=192)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument(
        "--drives", type=int, default=3, help="drives (raw) or sequences (odom); the last one is the test split"
    )
    parser.add_argument("--frames", type=int, default=60, help="frames per drive")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--overwrite", action="store_true", help="replace an earlier output of this generator")
    parser.add_argument("--no-progress", action="store_true")
    add_debug_flag(parser)
    args = parser.parse_args(argv)
    generate = generate_raw if args.kind == "raw" else generate_odom
    count = {"n_drives" if args.kind == "raw" else "n_sequences": args.drives}
    try:
        root = generate(args.out, height=args.height, width=args.width, n_frames=args.frames, seed=args.seed,
                        workers=args.workers, progress=not args.no_progress, overwrite=args.overwrite, **count)
    except SyntheticDataError as error:
        if args.debug:
            raise
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 2
    except USER_ERRORS as error:  # e.g. an output folder that cannot be written
        if args.debug:
            raise
        print(f"error: {one_line(error)}", file=sys.stderr)
        return 1
    print(root)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
