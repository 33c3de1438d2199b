"""The synthetic street: calibration, trajectory, scene layout and surface textures (deterministic functions of
world coordinates, so that a surface point has the same colour in every frame). See ``plgin_train.data.synthetic``
for the frames and conventions."""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

#: The first raw date folder; the generators' ``height, width`` arguments give the size of its images.
DATE = "2011_09_26"
#: KITTI's rectified image size and intrinsics (2011_09_26), scaled to the requested size.
KITTI_WIDTH, KITTI_HEIGHT = 1242, 375
KITTI_FOCAL, KITTI_CX, KITTI_CY = 721.5377, 609.5593, 172.854
#: KITTI raw's five recording dates: rectified width, height (``S_rect_02``) and ``P_rect_02``'s f, cx, cy.
#: ``n_dates`` dates are the first ones of this order.
KITTI_DATES: dict[str, tuple[int, int, float, float, float]] = {
    "2011_09_26": (KITTI_WIDTH, KITTI_HEIGHT, KITTI_FOCAL, KITTI_CX, KITTI_CY),
    "2011_09_28": (1224, 370, 707.0493, 604.0814, 180.5066),
    "2011_09_29": (1238, 374, 718.3351, 600.3891, 181.5122),
    "2011_09_30": (1226, 370, 707.0912, 601.8873, 183.1104),
    "2011_10_03": (1241, 376, 718.8560, 607.1928, 185.2157),
}
DATES = tuple(KITTI_DATES)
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
        date: the raw date folder whose rig this is.
    """

    K: np.ndarray
    height: int
    width: int
    r_rect_00: np.ndarray
    cam0_T_velo: np.ndarray
    date: str = DATE

    def p_rect(self, cam: int) -> np.ndarray:
        """(3, 4) ``P_rect_0c``: rectified camera 0 points -> homogeneous pixels of camera ``cam``."""
        return self.K @ _translation(BASELINES[cam])[:3]

    def rect_T_velo(self, cam: int) -> np.ndarray:
        """(4, 4) Velodyne -> rectified camera ``cam``: ``[I|b_c] R_rect_00 [R|T]_velo2cam``."""
        r_rect = np.eye(4)
        r_rect[:3, :3] = self.r_rect_00
        return _translation(BASELINES[cam]) @ r_rect @ self.cam0_T_velo


def date_size(date: str, height: int, width: int) -> tuple[int, int]:
    """Image size (height, width) of ``date`` when 2011_09_26's images are ``height`` x ``width``: the date's
    KITTI size scaled by the same factors, ``round(H_d height / 375)`` x ``round(W_d width / 1242)``."""
    if date not in KITTI_DATES:
        raise SyntheticDataError(f"unknown date {date!r}; KITTI's are {', '.join(DATES)}")
    date_width, date_height = KITTI_DATES[date][:2]
    return (
        int(np.floor(date_height * height / KITTI_HEIGHT + 0.5)),
        int(np.floor(date_width * width / KITTI_WIDTH + 0.5)),
    )


def make_calibration(height: int, width: int, date: str = DATE) -> Calibration:
    """KITTI-like calibration of ``date``'s rig at ``height`` x ``width`` (that date's images' own size).

    The intrinsics are the date's KITTI ``P_rect_02`` focal length and principal point scaled from the date's
    KITTI size (x by ``width / W_d``, y by ``height / H_d``); the extrinsics (baselines, ``R_rect_00``,
    Velodyne to camera) are the same for every date.
    """
    if date not in KITTI_DATES:
        raise SyntheticDataError(f"unknown date {date!r}; KITTI's are {', '.join(DATES)}")
    date_width, date_height, focal, cx, cy = KITTI_DATES[date]
    sx, sy = width / date_width, height / date_height
    K = np.array([[focal * sx, 0.0, cx * sx], [0.0, focal * sy, cy * sy], [0.0, 0.0, 1.0]])
    cam0_T_velo = np.eye(4)
    cam0_T_velo[:3, :3] = _VELO_BASE_R @ rotation_from_rotvec(_VELO_ROTVEC)
    cam0_T_velo[:3, 3] = _VELO_T
    return Calibration(K, height, width, rotation_from_rotvec(_R_RECT_ROTVEC), cam0_T_velo, date)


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
    """Axis-aligned boxes standing on the ground plane z = 0, in world coordinates, at one frame.

    Attributes:
        box_min, box_max: (M, 3) box corners at this frame.
        kind: (M,) material (building, car, pole, hedge).
        color: (M, 3) base albedo.
        params: (M, 5) facade parameters: window spacing, width, height, floor height, texture offset.
        sun: (3,) unit vector towards the sun.
        ground_offset: (2,) texture offset of the ground.
        motion: (M, 3) displacement per frame (zero for static boxes, along x for moving cars).
        shift: (M, 3) displacement of each box from its frame-0 position; textures are evaluated at
            ``point - shift``, so a moving car carries its texture with it.
    """

    box_min: np.ndarray
    box_max: np.ndarray
    kind: np.ndarray
    color: np.ndarray
    params: np.ndarray
    sun: np.ndarray
    ground_offset: np.ndarray
    motion: np.ndarray
    shift: np.ndarray

    @property
    def moving(self) -> np.ndarray:
        """(M,) bool: the boxes that move (the moving cars)."""
        return np.any(self.motion != 0.0, axis=1)

    def at_frame(self, frame: int) -> Scene:
        """The scene at ``frame``: every box at ``frame-0 position + frame * motion`` (itself if nothing moves)."""
        if not self.moving.any():
            return self
        shift = self.motion * float(frame)
        return replace(
            self, box_min=self.box_min - self.shift + shift, box_max=self.box_max - self.shift + shift, shift=shift
        )


def build_scene(seed: int, drive: int, x_min: float, x_max: float) -> Scene:
    """Lay out a street along world x over ``[x_min, x_max]`` closed by walls (so only the sky is unbounded).

    Buildings stand 6.5-15 m from the street axis on both sides, parked cars at 3.7-5.5 m, poles with a lamp
    arm at 5.85 m and hedges in the gaps between buildings.
    """
    rng = np.random.default_rng([seed, drive, 2])
    boxes: list[tuple[tuple[float, ...], tuple[float, ...], int, tuple[float, ...], tuple[float, ...]]] = []
    palette = np.array(
        [
            [0.62, 0.34, 0.26],
            [0.78, 0.72, 0.60],
            [0.55, 0.56, 0.58],
            [0.85, 0.80, 0.70],
            [0.45, 0.30, 0.22],
            [0.70, 0.62, 0.48],
            [0.60, 0.66, 0.70],
            [0.80, 0.55, 0.40],
        ]
    )

    def facade_params() -> tuple[float, ...]:
        return (
            rng.uniform(2.2, 3.5),
            rng.uniform(0.9, 1.5),
            rng.uniform(1.2, 1.8),
            rng.uniform(2.8, 3.6),
            rng.uniform(0.0, 200.0),
        )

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
                    boxes.append(
                        (
                            (x + 0.3, y0, 0.0),
                            (x + gap - 0.3, y1, rng.uniform(0.8, 1.3)),
                            _HEDGE,
                            green,
                            (0.0, 0.0, 0.0, 0.0, rng.uniform(0.0, 200.0)),
                        )
                    )
                x += gap
        x = x_min + rng.uniform(0.0, 5.0)
        while x < x_max:
            length = rng.uniform(3.8, 4.8)
            if rng.random() < 0.6:
                y0, y1 = sorted((side * 3.7, side * 5.5))
                paint = tuple(np.clip(rng.uniform(0.05, 0.9, size=3) ** 1.2, 0.03, 0.95))
                boxes.append(
                    (
                        (x, y0, 0.0),
                        (x + length, y1, rng.uniform(1.35, 1.7)),
                        _CAR,
                        paint,
                        (0.0, 0.0, 0.0, 0.0, rng.uniform(0.0, 200.0)),
                    )
                )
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
        motion=np.zeros((len(boxes), 3)),
        shift=np.zeros((len(boxes), 3)),
    )


#: Lane centres of the moving cars: the ego lane (driving ahead, away from the camera) and the oncoming lane.
_SAME_LANE, _ONCOMING_LANE = -1.75, 1.75


def add_moving_cars(
    scene: Scene, seed: int, drive: int, count: int, ego_x: np.ndarray, x_min: float, x_max: float
) -> Scene:
    """Append up to ``count`` cars driving along the street at constant speed (their own random stream, so the
    static street is unchanged).

    Even-numbered cars drive ahead in the ego lane (y ~ -1.75) at 1.45-1.8 m/frame, faster than the ego
    vehicle (at most ~1.32 m/frame), starting 8-12 m ahead and 12-20 m apart, so they never reach the camera;
    odd-numbered cars come the other way in the oncoming lane (y ~ +1.75) at 0.8-1.4 m/frame, spread so
    that they pass the camera during the drive. The cars of one lane share a speed (they never overlap);
    a car whose path over the drive would leave ``[x_min, x_max]`` (the street's end walls) is left out.

    Args:
        ego_x: (n_frames,) world x of the ego vehicle at each frame.
    """
    rng = np.random.default_rng([seed, drive, 5])
    n_frames = len(ego_x)
    speed_same, speed_oncoming = rng.uniform(1.45, 1.8), rng.uniform(0.8, 1.4)
    gap_same = rng.uniform(12.0, 20.0)
    n_oncoming = count // 2
    ego_speed = (ego_x[-1] - ego_x[0]) / max(n_frames - 1, 1)
    # oncoming car j meets the ego vehicle near frame (x0 - ego_x[0]) / (closing speed): spread over the drive
    low = max(ego_x[0] + 10.0, x_min + 3.0 + speed_oncoming * (n_frames - 1))
    high = max(ego_x[0] + 10.0 + (speed_oncoming + ego_speed) * (n_frames - 1), low + 8.0 * n_oncoming)
    spacing = (high - low) / max(n_oncoming, 1)
    boxes, motions = [], []
    for k in range(count):
        length, width, height = rng.uniform(3.8, 4.8), rng.uniform(1.6, 1.8), rng.uniform(1.35, 1.6)
        centre = rng.uniform(-0.2, 0.2)
        paint = tuple(np.clip(rng.uniform(0.05, 0.9, size=3) ** 1.2, 0.03, 0.95))
        offset = rng.uniform(0.0, 200.0)
        jitter = rng.uniform(0.0, 2.0)
        if k % 2 == 0:
            rear = ego_x[0] + rng.uniform(8.0, 12.0) + (k // 2) * gap_same
            y, speed = _SAME_LANE + centre, speed_same
            start, end = rear, rear + length + speed * (n_frames - 1)
        else:
            rear = low + (k // 2) * spacing + jitter
            y, speed = _ONCOMING_LANE + centre, -speed_oncoming
            start, end = rear + speed * (n_frames - 1), rear + length
        if start < x_min + 1.0 or end > x_max - 1.0:
            continue
        boxes.append(((rear, y - 0.5 * width, 0.0), (rear + length, y + 0.5 * width, height), paint, offset))
        motions.append((speed, 0.0, 0.0))
    if not boxes:
        return scene
    n_new = len(boxes)
    params = np.zeros((n_new, 5))
    params[:, 4] = [b[3] for b in boxes]
    return replace(
        scene,
        box_min=np.concatenate([scene.box_min, np.array([b[0] for b in boxes])]),
        box_max=np.concatenate([scene.box_max, np.array([b[1] for b in boxes])]),
        kind=np.concatenate([scene.kind, np.full(n_new, _CAR, dtype=np.int64)]),
        color=np.concatenate([scene.color, np.array([b[2] for b in boxes])]),
        params=np.concatenate([scene.params, params]),
        motion=np.concatenate([scene.motion, np.array(motions)]),
        shift=np.concatenate([scene.shift, np.zeros((n_new, 3))]),
    )


def exposure_gains(seed: int, drive: int, n_frames: int, amplitude: float) -> np.ndarray:
    """(n_frames,) per-frame image gain ``1 + amplitude * w``, ``w`` a smooth random wave in [-1, 1].

    ``w = 0.6 sin(2 pi i / P1 + a) + 0.4 sin(2 pi i / P2 + b)`` with periods P1 in [20, 40] and P2 in [8, 16]
    frames, so the gain stays within ``1 +- amplitude`` and changes by at most ~0.5 ``amplitude`` per frame;
    all ones when ``amplitude`` is 0.
    """
    if amplitude == 0.0:
        return np.ones(n_frames)
    rng = np.random.default_rng([seed, drive, 6])
    periods = rng.uniform(20.0, 40.0), rng.uniform(8.0, 16.0)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=2)
    frames = np.arange(n_frames, dtype=np.float64)
    wave = 0.6 * np.sin(2.0 * np.pi * frames / periods[0] + phases[0])
    wave += 0.4 * np.sin(2.0 * np.pi * frames / periods[1] + phases[1])
    return 1.0 + amplitude * wave


@functools.lru_cache(maxsize=8)
def drive_world(seed: int, drive: int, n_frames: int, moving_cars: int = 0) -> tuple[np.ndarray, Scene]:
    """Trajectory and frame-0 scene of a drive (with ``moving_cars`` moving cars), cached per process
    (workers rebuild them from four integers); :meth:`Scene.at_frame` moves the cars to a frame."""
    poses = drive_trajectory(seed, drive, n_frames)
    x = poses[:, 0, 3]
    x_min, x_max = float(x.min()) - 40.0, float(x.max()) + 150.0
    scene = build_scene(seed, drive, x_min, x_max)
    if moving_cars:
        scene = add_moving_cars(scene, seed, drive, moving_cars, x, x_min, x_max)
    return poses, scene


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


def ground_albedo(x: np.ndarray, y: np.ndarray, footprint: np.ndarray, offset: np.ndarray) -> np.ndarray:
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
    s: np.ndarray,
    z: np.ndarray,
    s_local: np.ndarray,
    z_local: np.ndarray,
    length: np.ndarray,
    color: np.ndarray,
    params: np.ndarray,
    footprint: np.ndarray,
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


def box_albedo(
    scene: Scene, box: np.ndarray, axis: np.ndarray, points: np.ndarray, footprint: np.ndarray
) -> np.ndarray:
    """Albedo (N, 3) of hit points (N, 3) on boxes ``box`` (N,) through faces normal to ``axis`` (N,)."""
    kind = scene.kind[box]
    color, params = scene.color[box], scene.params[box]
    # textures live on the boxes at their frame-0 positions (shift is zero for static boxes)
    shift = scene.shift[box]
    lo, hi = scene.box_min[box] - shift, scene.box_max[box] - shift
    points = points - shift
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
    albedo[mask] = _facade_albedo(
        s[mask], z[mask], s_local[mask], z_local[mask], (s_hi - s_lo)[mask], color[mask], params[mask], footprint[mask]
    )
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


def sky_color(directions: np.ndarray) -> np.ndarray:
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


def shade(scene: Scene, normals: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """Lambertian factor (N,) for unit normals (N, 3): ambient + sun, darker at the foot of walls."""
    diffuse = np.clip(normals @ scene.sun, 0.0, None)
    ambient = 0.42 + 0.08 * normals[:, 2]
    occlusion = 1.0 - 0.25 * np.exp(-np.clip(heights, 0.0, None) / 0.6) * (np.abs(normals[:, 2]) < 0.5)
    return (ambient + 0.6 * diffuse) * occlusion
