"""Tests of the synthetic KITTI generator: geometry, calibration chain, ground truth, splits, determinism.

The warping tests are written plainly here (numpy, bilinear sampling), independent of ``plgin_train.geometry``:
a target pixel p with depth z back-projects to ``X = z K^-1 [p, 1]``, moves to the source camera by
``source_T_target``, and is sampled at ``K X'`` in the source image. Measured on the session fixtures
(64x192, seed 0, drive 0001, frames 2-9 averaged): temporal warp t+1 -> t 0.0245 mean abs RGB error (in [0, 1])
vs 0.0768 unwarped, 0.0429 with depth x1.5, 0.0366 with x0.8; stereo right -> left 0.0190 vs 0.0968, 0.0515 with
depth x1.5; at half resolution (32x96) 0.0234 vs 0.0641, 0.0366 with x1.5.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from plgin_train.data import calib
from plgin_train.data.splits import parse_line
from plgin_train.data.synthetic import (
    DATE,
    SyntheticDataError,
    drive_trajectory,
    generate_odom,
    generate_raw,
    load_camera_poses,
    load_dense_depth,
    load_exposure,
    load_moving_mask,
    main,
)
from plgin_train.data.synthetic.scene import drive_world

DRIVE = f"{DATE}/{DATE}_drive_0001_sync"
FRAMES = range(2, 10)
#: KITTI's rectified size (width, height) and P_rect_02 f, cx, cy per date, written out for the tests.
KITTI = {
    "2011_09_26": (1242, 375, 721.5377, 609.5593, 172.854),
    "2011_09_28": (1224, 370, 707.0493, 604.0814, 180.5066),
    "2011_09_29": (1238, 374, 718.3351, 600.3891, 181.5122),
    "2011_09_30": (1226, 370, 707.0912, 601.8873, 183.1104),
    "2011_10_03": (1241, 376, 718.8560, 607.1928, 185.2157),
}


def meta(root: Path) -> dict:
    return json.loads((root / "synthetic_gt" / "meta.json").read_text())


def expected_size(date: str, height: int, width: int) -> tuple[int, int]:
    """(height, width) of ``date`` when 2011_09_26 is ``height`` x ``width``: KITTI's size x the same factors."""
    kitti_width, kitti_height = KITTI[date][:2]
    return int(np.floor(kitti_height * height / 375 + 0.5)), int(np.floor(kitti_width * width / 1242 + 0.5))


def expected_K(date: str, height: int, width: int) -> np.ndarray:
    """KITTI's P_rect_02 intrinsics of ``date`` scaled to that date's image size (x by W'/W_d, y by H'/H_d)."""
    kitti_width, kitti_height, focal, cx, cy = KITTI[date]
    sx, sy = width / kitti_width, height / kitti_height
    return np.array([[focal * sx, 0.0, cx * sx], [0.0, focal * sy, cy * sy], [0.0, 0.0, 1.0]])


def image_size(path: Path) -> tuple[int, int]:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert image is not None, path
    return image.shape[0], image.shape[1]


def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) float64 RGB in [0, 1]."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, path
    return image[:, :, ::-1].astype(np.float64) / 255.0


def raw_image(root: Path, folder: str, cam: int, frame: int) -> np.ndarray:
    return read_rgb(root / folder / f"image_0{cam}" / "data" / f"{frame:010d}.png")


def intrinsics(root: Path, cam: int, image: np.ndarray) -> np.ndarray:
    """(3, 3) K of ``P_rect_0c`` scaled from ``S_rect_0c`` to the image size (row 0 by W'/W, row 1 by H'/H)."""
    p_rect, (height, width) = calib.raw_projection(root / DATE, cam)
    K = p_rect[:, :3].copy()
    K[0] *= image.shape[1] / width
    K[1] *= image.shape[0] / height
    return K


def warp(
    source: np.ndarray, depth: np.ndarray, K: np.ndarray, source_T_target: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bilinearly sample ``source`` (H, W, 3) at the projections of the target pixels with ``depth`` (H, W).

    Returns the warped image (H, W, 3) and the mask (H, W) of pixels with depth > 0 whose projection lies
    in front of the source camera and inside the source image.
    """
    height, width = depth.shape
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    pixels = np.stack([u, v, np.ones_like(u)]).reshape(3, -1)
    points = (np.linalg.inv(K) @ pixels) * depth.reshape(1, -1)
    moved = source_T_target[:3, :3] @ points + source_T_target[:3, 3:]
    projected = K @ moved
    z = np.where(np.abs(projected[2]) > 1e-9, projected[2], 1e-9)
    us, vs = projected[0] / z, projected[1] / z
    valid = (depth.reshape(-1) > 0) & (moved[2] > 0.1) & (us >= 0) & (us <= width - 1) & (vs >= 0) & (vs <= height - 1)
    us, vs = np.where(valid, us, 0.0), np.where(valid, vs, 0.0)
    u0 = np.minimum(np.floor(us).astype(np.int64), width - 2)
    v0 = np.minimum(np.floor(vs).astype(np.int64), height - 2)
    a, b = (us - u0)[:, None], (vs - v0)[:, None]
    out = (
        source[v0, u0] * (1 - a) * (1 - b)
        + source[v0, u0 + 1] * a * (1 - b)
        + source[v0 + 1, u0] * (1 - a) * b
        + source[v0 + 1, u0 + 1] * a * b
    )
    return out.reshape(height, width, 3), valid.reshape(height, width)


def warp_errors(
    target: np.ndarray, source: np.ndarray, depth: np.ndarray, K: np.ndarray, source_T_target: np.ndarray
) -> tuple[float, float]:
    """Mean abs RGB error of the warped source and of the unwarped source, over the warp's valid mask."""
    warped, valid = warp(source, depth, K, source_T_target)
    return float(np.abs(warped - target)[valid].mean()), float(np.abs(source - target)[valid].mean())


def temporal_errors(root: Path, scale: float = 1.0, factor: int = 1) -> tuple[float, float]:
    """Average warp errors of frames t+1 -> t over ``FRAMES`` with depth x ``scale`` at 1/``factor`` resolution.

    At 1/factor resolution (block means of factor x factor pixels), coarse pixel i is centred on fine
    coordinate ``factor i + (factor - 1) / 2``, so ``K_c = [[fx/f, 0, (cx - (f-1)/2)/f], ...]``; the coarse depth
    is the harmonic mean of the block (1/z is affine in the pixel coordinates on a plane, so it is exact
    on planar surfaces), invalid where the block touches the sky.
    """
    poses = load_camera_poses(root, DRIVE, "l")
    warped_errors, identity_errors = [], []
    for frame in FRAMES:
        target, source = raw_image(root, DRIVE, 2, frame), raw_image(root, DRIVE, 2, frame + 1)
        depth = load_dense_depth(root, DRIVE, frame, "l").astype(np.float64)
        K = intrinsics(root, 2, target)
        if factor > 1:

            def down(x: np.ndarray) -> np.ndarray:
                blocks = x.reshape(x.shape[0] // factor, factor, x.shape[1] // factor, factor, *x.shape[2:])
                return blocks.mean(axis=(1, 3))

            valid = depth > 0
            inverse = down(np.where(valid, 1.0 / np.where(valid, depth, 1.0), 0.0))
            depth = np.where(down(valid.astype(np.float64)) == 1.0, 1.0 / np.maximum(inverse, 1e-12), 0.0)
            target, source = down(target), down(source)
            K = K.copy()
            K[:2, 2] -= (factor - 1) / 2
            K[:2] /= factor
        source_T_target = np.linalg.inv(poses[frame + 1]) @ poses[frame]
        warped_error, identity_error = warp_errors(target, source, depth * scale, K, source_T_target)
        warped_errors.append(warped_error)
        identity_errors.append(identity_error)
    return float(np.mean(warped_errors)), float(np.mean(identity_errors))


def test_temporal_warp_with_true_depth_and_pose_reconstructs(synthetic_raw_root: Path) -> None:
    """Frame t+1 warped into t with the true depth, K and ``(T_{t+1})^-1 T_t`` matches frame t far better than the
    unwarped frame; a depth scaled by 1.5 (or 0.8) is clearly worse: the textures are fixed to the surfaces."""
    warped, identity = temporal_errors(synthetic_raw_root)
    assert warped < 0.035
    assert warped < 0.45 * identity
    wrong_far, _ = temporal_errors(synthetic_raw_root, scale=1.5)
    wrong_near, _ = temporal_errors(synthetic_raw_root, scale=0.8)
    assert wrong_far > 1.5 * warped
    assert wrong_near > 1.2 * warped


def test_coarse_scale_warp_still_discriminates(synthetic_raw_root: Path) -> None:
    """At half the fixture resolution (32x96, ~1/7 of 640x192) the textures still carry structure: the true depth
    reconstructs much better than no warp and better than depth x1.5 (a photometric loss has gradients)."""
    warped, identity = temporal_errors(synthetic_raw_root, factor=2)
    wrong, _ = temporal_errors(synthetic_raw_root, scale=1.5, factor=2)
    assert warped < 0.5 * identity
    assert wrong > 1.3 * warped


def test_stereo_warp_with_calibrated_baseline(synthetic_raw_root: Path) -> None:
    """Right image (camera 3) warped into the left (camera 2) with ``X_3 = X_2 + (b_3 - b_2, 0, 0)``, where
    ``b_c = P_rect_0c[0, 3] / f``: b_3 - b_2 = -0.54 m (camera 3 is 0.54 m to the right)."""
    p2, _ = calib.raw_projection(synthetic_raw_root / DATE, 2)
    p3, _ = calib.raw_projection(synthetic_raw_root / DATE, 3)
    baseline = (p3[0, 3] - p2[0, 3]) / p2[0, 0]
    assert baseline == pytest.approx(-0.54, abs=1e-9)
    source_T_target = np.eye(4)
    source_T_target[0, 3] = baseline
    errors = []
    for frame in FRAMES:
        left, right = raw_image(synthetic_raw_root, DRIVE, 2, frame), raw_image(synthetic_raw_root, DRIVE, 3, frame)
        depth = load_dense_depth(synthetic_raw_root, DRIVE, frame, "l").astype(np.float64)
        K = intrinsics(synthetic_raw_root, 2, left)
        wrong, _ = warp_errors(left, right, 1.5 * depth, K, source_T_target)
        errors.append((*warp_errors(left, right, depth, K, source_T_target), wrong))
    warped, identity, wrong = np.mean(errors, axis=0)
    assert warped < 0.03
    assert warped < 0.3 * identity
    assert wrong > 2.0 * warped
    # the right camera's own depth map reconstructs the right image from the left one as well
    right_depth = load_dense_depth(synthetic_raw_root, DRIVE, 5, "r").astype(np.float64)
    left, right = raw_image(synthetic_raw_root, DRIVE, 2, 5), raw_image(synthetic_raw_root, DRIVE, 3, 5)
    warped_right, identity_right = warp_errors(right, left, right_depth, K, np.linalg.inv(source_T_target))
    assert warped_right < 0.3 * identity_right


def velodyne_errors(
    calib_dir: Path, root: Path, frame: int, folder: str = DRIVE, min_pixels: int = 2000, **projection: str
) -> np.ndarray:
    """|sparse - dense| / dense at pixels where both the projected scan and the dense depth are valid."""
    scan = root / folder / "velodyne_points" / "data" / f"{frame:010d}.bin"
    sparse = calib.velodyne_to_depth_map(calib_dir, scan, cam=2, **projection)
    dense = load_dense_depth(root, folder, frame, "l")
    assert sparse.shape == dense.shape
    both = (sparse > 0) & (dense > 0)
    assert both.sum() > min_pixels
    return np.abs(sparse[both] - dense[both]) / dense[both]


def first_drive_per_date(root: Path) -> list[str]:
    """The first drive folder of each date of a generated raw tree (from meta.json)."""
    firsts: dict[str, str] = {}
    for drive in meta(root)["drives"]:
        firsts.setdefault(drive["date"], drive["folder"])
    return list(firsts.values())


def test_velodyne_projection_lands_on_dense_depth(synthetic_raw_root: Path, tmp_path: Path) -> None:
    """Scans projected by ``P_rect_02 R_rect_00 [R|T]_velo2cam`` (camera z, plain rounding) with each date's own
    calibration files match the dense depth: a point lies <= 0.5 px from the pixel centre it is rounded to,
    which on the ground 5-20 m away changes the depth by < 1 % (measured median 0.5 %, 0.04 m). Dropping
    R_rect_00 (a 0.46 deg, ~1 px rotation) more than doubles the error; monodepth2's legacy recipe (LiDAR x,
    round - 1) is off by ~0.24 m (the LiDAR x offset and the one-pixel shift). Runs over the first drive of every
    date of the fixture."""
    for folder in first_drive_per_date(synthetic_raw_root):
        date_dir = synthetic_raw_root / folder.split("/")[0]
        no_rect = tmp_path / folder.split("/")[0] / "no_rect"
        no_rect.mkdir(parents=True)
        shutil.copy(date_dir / "calib_velo_to_cam.txt", no_rect)
        entries = calib.read_calib_file(date_dir / "calib_cam_to_cam.txt")
        entries["R_rect_00"] = np.eye(3)
        calib.write_calib_file(no_rect / "calib_cam_to_cam.txt", entries)
        for frame in (3, 8):
            plain = dict(depth_source="camera_z", rounding="round")
            correct = np.median(velodyne_errors(date_dir, synthetic_raw_root, frame, folder, **plain))
            without_rect = np.median(velodyne_errors(no_rect, synthetic_raw_root, frame, folder, **plain))
            legacy = velodyne_errors(
                date_dir, synthetic_raw_root, frame, folder, depth_source="lidar_x", rounding="monodepth2"
            )
            assert correct < 0.008, folder
            assert without_rect > 1.8 * correct, folder
            assert np.median(legacy) > 3 * correct, folder
    scan = calib.load_velodyne_points(synthetic_raw_root / DRIVE / "velodyne_points" / "data" / f"{3:010d}.bin")
    distance = np.linalg.norm(scan[:, :3], axis=1)
    elevation = np.degrees(np.arcsin(scan[:, 2] / distance))
    assert scan.dtype == np.float32 and scan.shape[1] == 4 and len(scan) > 20000
    assert distance.max() <= 80.0 + 1e-3
    assert elevation.min() > -25.5 and elevation.max() < 2.5
    assert 0.0 <= scan[:, 3].min() and scan[:, 3].max() <= 1.0
    # the lowest beams hit the ground 1.73 m below the scanner (pitch/roll < 0.3 deg)
    ground = scan[(elevation < -20.0) & (distance < 5.0)]
    assert np.median(ground[:, 2]) == pytest.approx(-1.73, abs=0.05)


def test_odometry_poses_follow_the_generated_motion(synthetic_odom_root: Path) -> None:
    """``poses/NN.txt`` is the rectified camera 0 pose ``inv(W_0) W_i`` with ``W_i = world_T_velo_i Tr^-1``
    (Tr from calib.txt), identity at frame 0; camera 2's GT poses are the same motion seen from a camera
    offset by b_2: ``B P0_i B^-1`` with ``B = [I | (b_2, 0, 0)]``."""
    sequence = 1
    poses = calib.read_odometry_poses(synthetic_odom_root / "poses" / f"{sequence:02d}.txt")
    odom_calib = calib.read_odometry_calib(synthetic_odom_root / "sequences" / f"{sequence:02d}" / "calib.txt")
    world_T_velo = drive_trajectory(0, sequence, len(poses))
    world_T_cam0 = world_T_velo @ np.linalg.inv(odom_calib["Tr"])
    expected = np.linalg.inv(world_T_cam0[0]) @ world_T_cam0
    assert np.array_equal(poses[0], np.eye(4))
    np.testing.assert_allclose(poses, expected, atol=1e-7)
    relative = np.linalg.inv(poses[:-1]) @ poses[1:]
    np.testing.assert_allclose(relative, np.linalg.inv(expected[:-1]) @ expected[1:], atol=1e-7)
    step = np.linalg.norm(relative[:, :3, 3], axis=1)
    angle = np.degrees(np.arccos(np.clip((np.trace(relative[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert np.all((step > 0.65) & (step < 1.4))
    assert np.all(relative[:, 2, 3] > 0.6)  # forward is camera +z
    assert np.all(angle < 1.2)
    b2 = odom_calib["P2"][0, 3] / odom_calib["P2"][0, 0]
    offset = np.eye(4)
    offset[0, 3] = b2
    camera2 = load_camera_poses(synthetic_odom_root, str(sequence), "l")
    np.testing.assert_allclose(camera2, offset @ poses @ np.linalg.inv(offset), atol=1e-7)


def test_raw_camera_poses_follow_the_calibration_chain(synthetic_raw_root: Path) -> None:
    """``poses_02.txt`` of drive k+1 equals ``inv(W_0) W_i`` with ``W_i = world_T_velo_i (rect2_T_velo)^-1``
    and ``rect2_T_velo = [I | (b_2, 0, 0)] R_rect_00 [R|T]_velo2cam`` read from its date's calibration files."""
    for drive, folder in enumerate(meta(synthetic_raw_root)["folders"]):
        date_dir = synthetic_raw_root / folder.split("/")[0]
        cam2cam = calib.read_calib_file(date_dir / "calib_cam_to_cam.txt")
        velo2cam = calib.read_calib_file(date_dir / "calib_velo_to_cam.txt")
        for cam, side in ((2, "l"), (3, "r")):
            rect_T_velo = np.eye(4)
            rect_T_velo[:3, :3] = cam2cam["R_rect_00"].reshape(3, 3) @ velo2cam["R"].reshape(3, 3)
            rect_T_velo[:3, 3] = cam2cam["R_rect_00"].reshape(3, 3) @ velo2cam["T"]
            p_rect = cam2cam[f"P_rect_0{cam}"].reshape(3, 4)
            rect_T_velo[0, 3] += p_rect[0, 3] / p_rect[0, 0]
            poses = load_camera_poses(synthetic_raw_root, folder, side)
            world_T_cam = drive_trajectory(0, drive, len(poses)) @ np.linalg.inv(rect_T_velo)
            np.testing.assert_allclose(poses, np.linalg.inv(world_T_cam[0]) @ world_T_cam, atol=1e-7)


def test_calibration_files_are_complete_and_kitti_like(synthetic_raw_root: Path, synthetic_odom_root: Path) -> None:
    """All devkit keys exist; R_rect_00 is a ~0.46 deg rotation; P_rect_0c = K [I | (b_c, 0, 0)] with
    b = 0, -0.54, 0.06, -0.48; the unrectified extrinsics satisfy R_rect_0c R_0c = R_rect_00 and
    R_rect_0c T_0c = (b_c, 0, 0); f/cx/cy are KITTI's scaled from 1242x375 to 192x64."""
    date_dir = synthetic_raw_root / DATE
    cam2cam = calib.read_calib_file(date_dir / "calib_cam_to_cam.txt")
    assert "calib_time" in (date_dir / "calib_cam_to_cam.txt").read_text()
    for cam in range(4):
        sizes = (("S", 2), ("K", 9), ("D", 5), ("R", 9), ("T", 3), ("S_rect", 2), ("R_rect", 9), ("P_rect", 12))
        for key, size in sizes:
            calib.require(cam2cam, f"{key}_0{cam}", size, "calib_cam_to_cam.txt")
    calib.require(cam2cam, "corner_dist", 1, "calib_cam_to_cam.txt")
    r_rect = cam2cam["R_rect_00"].reshape(3, 3)
    angle = np.degrees(np.arccos((np.trace(r_rect) - 1) / 2))
    assert 0.3 < angle < 0.7
    np.testing.assert_allclose(r_rect @ r_rect.T, np.eye(3), atol=1e-9)
    for cam, baseline in enumerate((0.0, -0.5372, 0.06, -0.48)):
        p_rect = cam2cam[f"P_rect_0{cam}"].reshape(3, 4)
        assert p_rect[0, 3] / p_rect[0, 0] == pytest.approx(baseline, abs=1e-9)
        np.testing.assert_array_equal(p_rect[1:, 3], [0.0, 0.0])
        np.testing.assert_array_equal(cam2cam[f"S_rect_0{cam}"], [192, 64])
        r_0c, t_0c = cam2cam[f"R_0{cam}"].reshape(3, 3), cam2cam[f"T_0{cam}"]
        r_rect_0c = cam2cam[f"R_rect_0{cam}"].reshape(3, 3)
        np.testing.assert_allclose(r_rect_0c @ r_0c, r_rect, atol=1e-9)
        np.testing.assert_allclose(r_rect_0c @ t_0c, [baseline, 0.0, 0.0], atol=1e-9)
    p2 = cam2cam["P_rect_02"].reshape(3, 4)
    np.testing.assert_allclose(
        p2[:, :3],
        [[721.5377 * 192 / 1242, 0, 609.5593 * 192 / 1242], [0, 721.5377 * 64 / 375, 172.854 * 64 / 375], [0, 0, 1]],
        atol=1e-6,
    )
    # every date folder: its own size (KITTI's scaled like 1242x375 -> 192x64) and its own intrinsics
    for date in meta(synthetic_raw_root)["dates"]:
        height, width = expected_size(date, 64, 192)
        cam2cam_d = calib.read_calib_file(synthetic_raw_root / date / "calib_cam_to_cam.txt")
        for cam in range(4):
            np.testing.assert_array_equal(cam2cam_d[f"S_rect_0{cam}"], [width, height])
            np.testing.assert_allclose(
                cam2cam_d[f"P_rect_0{cam}"].reshape(3, 4)[:, :3], expected_K(date, height, width), atol=1e-6
            )
    velo2cam = calib.read_calib_file(date_dir / "calib_velo_to_cam.txt")
    np.testing.assert_allclose(velo2cam["R"].reshape(3, 3), [[0, -1, 0], [0, 0, -1], [1, 0, 0]], atol=0.02)
    np.testing.assert_allclose(velo2cam["T"], [-0.004, -0.076, -0.27], atol=0.005)
    imu2velo = calib.read_calib_file(date_dir / "calib_imu_to_velo.txt")
    calib.require(imu2velo, "R", 9, "calib_imu_to_velo.txt")
    calib.require(imu2velo, "T", 3, "calib_imu_to_velo.txt")
    # odometry: P0..P3 identical to the raw P_rect, Tr = R_rect_00 [R|T]_velo2cam (Velodyne -> rectified camera 0)
    odom = calib.read_odometry_calib(synthetic_odom_root / "sequences" / "00" / "calib.txt")
    for cam in range(4):
        np.testing.assert_allclose(odom[f"P{cam}"], cam2cam[f"P_rect_0{cam}"].reshape(3, 4), atol=1e-9)
    velo_T = np.eye(4)
    velo_T[:3, :3], velo_T[:3, 3] = velo2cam["R"].reshape(3, 3), velo2cam["T"]
    np.testing.assert_allclose(odom["Tr"][:3], (r_rect @ velo_T[:3]), atol=1e-9)


def test_layout_timestamps_and_ground_truth(synthetic_raw_root: Path, synthetic_odom_root: Path) -> None:
    """Every frame has both images, a scan and both depth maps; timestamps are KITTI lines at 10 Hz; depth is
    float32 at the image size, 0 only on the sky (top rows) and positive on the road (bottom rows)."""
    drives = meta(synthetic_raw_root)["drives"]
    assert [drive["folder"].split("/")[1] for drive in drives][:3] == [
        f"{d['date']}_drive_{k + 1:04d}_sync" for k, d in enumerate(drives[:3])
    ]
    for drive in drives:
        folder = synthetic_raw_root / drive["folder"]
        for sub, ext in (("image_02", "png"), ("image_03", "png"), ("velodyne_points", "bin")):
            names = sorted(p.name for p in (folder / sub / "data").iterdir())
            assert names == [f"{i:010d}.{ext}" for i in range(14)]
            stamps = (folder / sub / "timestamps.txt").read_text().splitlines()
            assert len(stamps) == 14
            day = drive["date"].replace("_", "-")
            assert all(re.fullmatch(rf"{day} \d\d:\d\d:\d\d\.\d{{9}}", line) for line in stamps)
            seconds = [float(line[-12:]) for line in stamps]
            np.testing.assert_allclose(np.diff(seconds) % 60, 0.1, atol=1e-6)
        assert image_size(folder / "image_03" / "data" / f"{13:010d}.png") == (drive["height"], drive["width"])
    depth = load_dense_depth(synthetic_raw_root, DRIVE, 0, "r")
    image = raw_image(synthetic_raw_root, DRIVE, 3, 0)
    assert depth.dtype == np.float32 and depth.shape == image.shape[:2] == (64, 192)
    assert (depth[:3] == 0).any() and (depth[-5:] > 0).all() and depth.max() < 500
    for cam in (2, 3):
        names = sorted(p.name for p in (synthetic_odom_root / "sequences" / "02" / f"image_{cam}").iterdir())
        assert names == [f"{i:06d}.png" for i in range(14)]
    assert load_dense_depth(synthetic_odom_root, "2", 13, "r").shape == (64, 192)
    assert load_camera_poses(synthetic_odom_root, "02").shape == (14, 4, 4)
    times = np.loadtxt(synthetic_odom_root / "sequences" / "02" / "times.txt")
    np.testing.assert_allclose(times, np.arange(14) * 0.1, atol=1e-6)


def test_splits_frames_exist_with_neighbours(synthetic_raw_root: Path, synthetic_odom_root: Path) -> None:
    """Split frames and their +-2 neighbours exist; train/val mix both sides; the test drives (meta.json's
    test_folders / test_sequences, the last ones) appear in no train/val line; odometry test lines cover every
    frame of each test sequence with side l."""
    splits = synthetic_raw_root / "splits"
    lines = {mode: (splits / f"{mode}_files.txt").read_text().split("\n")[:-1] for mode in ("train", "val", "test")}
    for mode_lines in lines.values():
        assert mode_lines
        for line in mode_lines:
            assert re.fullmatch(r"(2011_\d\d_\d\d)/\1_drive_\d{4}_sync \d{10} [lr]", line)
            folder, frame, side = parse_line(line)
            for offset in (0, -2, -1, 1, 2):
                camera = f"image_0{2 if side == 'l' else 3}"
                image = synthetic_raw_root / folder / camera / "data" / f"{frame + offset:010d}.png"
                assert image.is_file(), line
    train_val = [parse_line(line) for line in lines["train"] + lines["val"]]
    test = [parse_line(line) for line in lines["test"]]
    assert {folder for folder, _, _ in test} == set(meta(synthetic_raw_root)["test_folders"])
    assert not {folder for folder, _, _ in test} & {folder for folder, _, _ in train_val}
    assert {side for _, _, side in train_val} == {"l", "r"} and {side for _, _, side in test} == {"l"}
    assert not set(lines["train"]) & set(lines["val"])

    splits = synthetic_odom_root / "splits"
    odom_lines = [line for mode in ("train", "val") for line in (splits / f"{mode}_files.txt").read_text().splitlines()]
    train_val = [parse_line(line) for line in odom_lines]
    for folder, frame, side in train_val:
        for offset in (0, -2, -1, 1, 2):
            camera = f"image_{2 if side == 'l' else 3}"
            image = synthetic_odom_root / "sequences" / f"{int(folder):02d}" / camera / f"{frame + offset:06d}.png"
            assert image.is_file()
    sequences = meta(synthetic_odom_root)["sequences"]
    tested = meta(synthetic_odom_root)["test_sequences"]
    assert {folder for folder, _, _ in train_val} == {str(int(n)) for n in sequences if n not in tested}
    for sequence in tested:
        test = (splits / f"test_files_{sequence}.txt").read_text().splitlines()
        assert test == [f"{int(sequence)} {frame} l" for frame in range(14)]


def test_same_seed_same_bytes_other_seed_other_images(tmp_path: Path) -> None:
    """Generation is a pure function of the arguments (whatever the number of workers); another seed changes
    the street and the motion."""
    kwargs = dict(height=32, width=64, n_drives=2, n_frames=5, progress=False)
    first = generate_raw(tmp_path / "a", seed=0, workers=1, **kwargs)
    second = generate_raw(tmp_path / "b", seed=0, workers=2, **kwargs)
    other = generate_raw(tmp_path / "c", seed=1, workers=2, **kwargs)
    files = sorted(p.relative_to(first) for p in first.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(second) for p in second.rglob("*") if p.is_file())
    assert len(files) > 50
    for relative in files:
        assert (first / relative).read_bytes() == (second / relative).read_bytes(), relative
    image = Path(DATE) / f"{DATE}_drive_0001_sync" / "image_02" / "data" / f"{2:010d}.png"
    assert np.abs(read_rgb(first / image) - read_rgb(other / image)).mean() > 0.02


def test_errors_name_the_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Non-empty output folders, bad sizes and counts, and missing ground truth fail with clear messages;
    ``--overwrite`` replaces only an earlier output of the generator."""
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(SyntheticDataError, match="exists and is not empty"):
        generate_raw(foreign, height=32, width=64, n_frames=5, progress=False)
    with pytest.raises(SyntheticDataError, match="refusing to overwrite"):
        generate_raw(foreign, height=32, width=64, n_frames=5, progress=False, overwrite=True)
    assert (foreign / "notes.txt").read_text() == "keep me"
    with pytest.raises(SyntheticDataError, match="height must be >= 16, got 8"):
        generate_raw(tmp_path / "x", height=8, progress=False)
    with pytest.raises(SyntheticDataError, match="width must be an integer"):
        generate_odom(tmp_path / "x", width=64.0, progress=False)
    with pytest.raises(SyntheticDataError, match="n_frames must be >= 5"):
        generate_raw(tmp_path / "x", n_frames=4, progress=False)
    with pytest.raises(SyntheticDataError, match="n_drives must be >= 2"):
        generate_raw(tmp_path / "x", n_drives=1, progress=False)
    with pytest.raises(SyntheticDataError, match="n_sequences must be >= 2"):
        generate_odom(tmp_path / "x", n_sequences=1, progress=False)
    assert not (tmp_path / "x").exists()
    with pytest.raises(SyntheticDataError, match="synthetic depth not found: .*depth_02"):
        load_dense_depth(tmp_path, DRIVE, 0)
    with pytest.raises(SyntheticDataError, match="side must be 'l' or 'r'"):
        load_camera_poses(tmp_path, "01", side="left")

    out = str(tmp_path / "cli")
    args = ["odom", "--out", out, "--height", "16", "--width", "32", "--drives", "2", "--frames", "5"]
    args += ["--workers", "1", "--no-progress"]
    assert main(args) == 0
    assert main(args) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert main(args + ["--overwrite"]) == 0
    assert (Path(out) / "poses" / "01.txt").is_file()


# ------------------------------------------------------------------------------- the KITTI-shaped twin
#: Tiny twin trees: 2 dates (2011_09_26 at 32x96, 2011_09_28 at 32x95), 4 drives x 7 frames, the last 2 tested.
TWIN = dict(height=32, width=96, n_drives=4, n_frames=7, n_dates=2, n_test_drives=2, seed=0, workers=2, progress=False)


@pytest.fixture(scope="module")
def twin_static(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate_raw(tmp_path_factory.mktemp("twin") / "static", **TWIN)


@pytest.fixture(scope="module")
def twin_moving(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same drives with 3 moving cars each."""
    return generate_raw(tmp_path_factory.mktemp("twin") / "moving", moving_cars=3, **TWIN)


def test_twin_dates_have_their_own_size_and_calibration(twin_static: Path) -> None:
    """Drive k is on date k mod 2; each date's images, depth maps, S_rect_0c and P_rect_0c have that date's size
    (KITTI's scaled by 96/1242 and 32/375: 2011_09_28's 1224x370 -> 95x32) and intrinsics (its P_rect_02 scaled);
    the unrectified S_0c is 1392x512 scaled alike."""
    info = meta(twin_static)
    assert info["dates"] == ["2011_09_26", "2011_09_28"]
    assert info["sizes"] == {"2011_09_26": [32, 96], "2011_09_28": [32, 95]}
    assert expected_size("2011_09_28", 32, 96) == (32, 95) and expected_size("2011_09_28", 64, 192) == (63, 189)
    folders = [drive["folder"] for drive in info["drives"]]
    assert folders == [
        "2011_09_26/2011_09_26_drive_0001_sync",
        "2011_09_28/2011_09_28_drive_0002_sync",
        "2011_09_26/2011_09_26_drive_0003_sync",
        "2011_09_28/2011_09_28_drive_0004_sync",
    ]
    assert sorted(p.name for p in twin_static.iterdir()) == ["2011_09_26", "2011_09_28", "splits", "synthetic_gt"]
    for drive in info["drives"]:
        date, folder = drive["date"], drive["folder"]
        height, width = expected_size(date, 32, 96)
        assert (drive["height"], drive["width"]) == (height, width)
        for cam, side in ((2, "l"), (3, "r")):
            assert image_size(twin_static / folder / f"image_0{cam}" / "data" / f"{3:010d}.png") == (height, width)
            assert load_dense_depth(twin_static, folder, 3, side).shape == (height, width)
        cam2cam = calib.read_calib_file(twin_static / date / "calib_cam_to_cam.txt")
        kitti_width, kitti_height = KITTI[date][:2]
        for cam in range(4):
            np.testing.assert_array_equal(cam2cam[f"S_rect_0{cam}"], [width, height])
            p_rect = cam2cam[f"P_rect_0{cam}"].reshape(3, 4)
            np.testing.assert_allclose(p_rect[:, :3], expected_K(date, height, width), atol=1e-9)
            np.testing.assert_array_equal(
                cam2cam[f"S_0{cam}"], [round(1392 * width / kitti_width), round(512 * height / kitti_height)]
            )
        p_rect, size = calib.raw_projection(twin_static / date, 2)
        assert size == (height, width)
    k26 = calib.raw_projection(twin_static / "2011_09_26", 2)[0][:, :3]
    k28 = calib.raw_projection(twin_static / "2011_09_28", 2)[0][:, :3]
    assert abs(k26[1, 2] - k28[1, 2]) > 0.5  # cy 14.75 vs 15.61 px: the dates differ by more than rounding


def test_twin_splits_mix_dates(twin_static: Path) -> None:
    """Train, val and test lines each hold both dates (so both image sizes); the test split is the last two
    drives' middle frames and no train/val line comes from them."""
    splits = twin_static / "splits"
    dates = {}
    for mode in ("train", "val", "test"):
        lines = [parse_line(line) for line in (splits / f"{mode}_files.txt").read_text().splitlines()]
        dates[mode] = {folder.split("/")[0] for folder, _, _ in lines}
        assert dates[mode] == {"2011_09_26", "2011_09_28"}, mode
        if mode == "test":
            assert [(folder, frame) for folder, frame, _ in lines] == [
                (folder, frame) for folder in meta(twin_static)["test_folders"] for frame in range(2, 5)
            ]
        else:
            assert {folder for folder, _, _ in lines} <= {
                "2011_09_26/2011_09_26_drive_0001_sync",
                "2011_09_28/2011_09_28_drive_0002_sync",
            }
    assert meta(twin_static)["test_folders"] == [
        "2011_09_26/2011_09_26_drive_0003_sync",
        "2011_09_28/2011_09_28_drive_0004_sync",
    ]


def test_twin_velodyne_matches_dense_depth_per_date(twin_moving: Path, tmp_path: Path) -> None:
    """Each date's scans projected with that date's calibration files land on its dense depth (moving cars
    included: scan and images see the cars at the same per-frame positions): median error < 1.5 % at 32x96
    (measured 0.6-0.9 %; ~0.5 px of rounding on a ~55 px focal length), errors > 5 % (at occlusion edges)
    on < 12 % of the points (measured 6-9 %). With the other date's intrinsics at the same size (cy differs by
    0.9 px) that fraction more than doubles (measured 16-34 %). Returns on moving-car pixels agree as well."""
    other = {"2011_09_26": "2011_09_28", "2011_09_28": "2011_09_26"}
    for folder in first_drive_per_date(twin_moving):
        date = folder.split("/")[0]
        height, width = expected_size(date, 32, 96)
        wrong = tmp_path / date
        wrong.mkdir()
        shutil.copy(twin_moving / date / "calib_velo_to_cam.txt", wrong)
        entries = calib.read_calib_file(twin_moving / date / "calib_cam_to_cam.txt")
        p_rect = entries["P_rect_02"].reshape(3, 4).copy()
        K_wrong = expected_K(other[date], height, width)
        p_rect[:, :3] = K_wrong
        p_rect[0, 3] = K_wrong[0, 0] * 0.06
        entries["P_rect_02"] = p_rect
        calib.write_calib_file(wrong / "calib_cam_to_cam.txt", entries)
        on_cars = []
        for frame in (1, 3, 5):
            errors = velodyne_errors(twin_moving / date, twin_moving, frame, folder, min_pixels=1500)
            wrong_errors = velodyne_errors(wrong, twin_moving, frame, folder, min_pixels=1500)
            assert np.median(errors) < 0.015, (folder, frame)
            outliers, wrong_outliers = (errors > 0.05).mean(), (wrong_errors > 0.05).mean()
            assert outliers < 0.12 and wrong_outliers > 1.8 * outliers, (folder, frame)
            scan = twin_moving / folder / "velodyne_points" / "data" / f"{frame:010d}.bin"
            sparse = calib.velodyne_to_depth_map(twin_moving / date, scan, cam=2)
            dense = load_dense_depth(twin_moving, folder, frame, "l")
            cars = load_moving_mask(twin_moving, folder, frame, "l") & (sparse > 0)
            on_cars.append(np.abs(sparse[cars] - dense[cars]) / dense[cars])
        on_cars_all = np.concatenate(on_cars)
        assert len(on_cars_all) > 50 and np.median(on_cars_all) < 0.015


def test_odometry_sequences_cycle_through_the_dates_sizes(tmp_path: Path) -> None:
    """Sequence k has the size and calib.txt of date k mod n_dates (here 3 dates at 24x80 for 2011_09_26:
    24x80, 24x79, 24x80 with different intrinsics), PNG images, poses from its own Tr; the sizes differ. The
    last two sequences have a test file each; masks and gains are written as for raw."""
    root = generate_odom(
        tmp_path / "odom",
        height=24,
        width=80,
        n_sequences=3,
        n_frames=5,
        n_dates=3,
        workers=2,
        progress=False,
        n_test_drives=2,
        moving_cars=2,
        exposure=0.1,
    )
    info = meta(root)
    sizes = set()
    for k, (drive, date) in enumerate(zip(info["drives"], ["2011_09_26", "2011_09_28", "2011_09_29"])):
        assert drive["folder"] == f"{k:02d}" and drive["date"] == date
        height, width = expected_size(date, 24, 80)
        sizes.add((height, width))
        sequence = root / "sequences" / f"{k:02d}"
        for cam in (2, 3):
            names = sorted(p.name for p in (sequence / f"image_{cam}").iterdir())
            assert names == [f"{i:06d}.png" for i in range(5)]
            assert image_size(sequence / f"image_{cam}" / "000004.png") == (height, width)
        odom = calib.read_odometry_calib(sequence / "calib.txt")
        for cam in range(4):
            np.testing.assert_allclose(odom[f"P{cam}"][:, :3], expected_K(date, height, width), atol=1e-9)
        assert load_dense_depth(root, str(k), 4, "r").shape == (height, width)
        assert load_moving_mask(root, str(k), 4, "r").shape == (height, width)
        assert load_exposure(root, f"{k:02d}").shape == (5,)
        poses = calib.read_odometry_poses(root / "poses" / f"{k:02d}.txt")
        world_T_cam0 = drive_trajectory(0, k, 5) @ np.linalg.inv(odom["Tr"])
        np.testing.assert_allclose(poses, np.linalg.inv(world_T_cam0[0]) @ world_T_cam0, atol=1e-7)
    assert len(sizes) == 2  # 24x80 twice (2011_09_26, 2011_09_29) and 24x79
    assert sorted(p.name for p in (root / "splits").iterdir()) == [
        "test_files_01.txt",
        "test_files_02.txt",
        "train_files.txt",
        "val_files.txt",
    ]
    train_val = [(root / "splits" / f"{mode}_files.txt").read_text().splitlines() for mode in ("train", "val")]
    assert {line.split()[0] for lines in train_val for line in lines if line} == {"0"}
    assert expected_size("2011_09_28", 24, 80) == (24, 79)


def test_one_date_is_the_single_date_layout(tmp_path: Path) -> None:
    """``n_dates=1`` puts every drive on 2011_09_26 at one size; drive 0001 (always on 2011_09_26) is
    byte-identical whatever ``n_dates``, as are its ground truth and scans: a date changes only its drives'
    folders, size and calibration."""
    kwargs = dict(height=16, width=48, n_drives=2, n_frames=5, workers=2, progress=False)
    one = generate_raw(tmp_path / "one", n_dates=1, **kwargs)
    two = generate_raw(tmp_path / "two", n_dates=2, **kwargs)
    assert meta(one)["folders"] == [f"{DATE}/{DATE}_drive_0001_sync", f"{DATE}/{DATE}_drive_0002_sync"]
    assert meta(two)["folders"][1] == "2011_09_28/2011_09_28_drive_0002_sync"
    assert sorted(p.name for p in one.iterdir()) == [DATE, "splits", "synthetic_gt"]
    for base in (Path(DRIVE), Path("synthetic_gt") / DRIVE, Path(DATE) / "calib_cam_to_cam.txt"):
        files = (
            sorted(p.relative_to(one) for p in (one / base).rglob("*") if p.is_file())
            if (one / base).is_dir()
            else [base]
        )
        assert files
        for relative in files:
            assert (one / relative).read_bytes() == (two / relative).read_bytes(), relative
    assert image_size(one / f"{DATE}/{DATE}_drive_0002_sync/image_02/data/{0:010d}.png") == (16, 48)
    assert image_size(two / f"2011_09_28/2011_09_28_drive_0002_sync/image_02/data/{0:010d}.png") == (16, 47)


def test_moving_car_masks_are_where_a_moving_car_is_hit(twin_static: Path, twin_moving: Path) -> None:
    """The static street is the same with and without moving cars (their own random stream), so a pixel centre's
    ray hits a moving car exactly where the two depth maps differ: the mask equals that set, for both cameras
    of every frame. Off the (dilated) masks the images are identical; masks are non-empty."""
    for drive in meta(twin_moving)["drives"]:
        folder = drive["folder"]
        for frame in range(7):
            for cam, side in ((2, "l"), (3, "r")):
                mask = load_moving_mask(twin_moving, folder, frame, side)
                static = load_dense_depth(twin_static, folder, frame, side)
                moving = load_dense_depth(twin_moving, folder, frame, side)
                assert mask.shape == static.shape == (drive["height"], drive["width"])
                np.testing.assert_array_equal(mask, static != moving)
                assert np.all(moving[mask] > 0) and np.all((moving < static)[mask & (static > 0)])
                near_car = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
                image = Path(folder) / f"image_0{cam}" / "data" / f"{frame:010d}.png"
                np.testing.assert_array_equal(
                    read_rgb(twin_static / image)[~near_car], read_rgb(twin_moving / image)[~near_car]
                )
        assert sum(load_moving_mask(twin_moving, folder, frame).sum() for frame in range(7)) > 100


def test_moving_cars_move_by_their_speed(twin_moving: Path) -> None:
    """Box k at frame i is at its frame-0 position + i x speed (static boxes stay); ego-lane cars drive ahead at
    1.45-1.8 m/frame, oncoming ones at 0.8-1.4 m/frame the other way. Back-projected, the masked pixels of
    frame i lie on the surface of a moving box at its frame-i position, not at its frame-0 one."""
    info = meta(twin_moving)
    for drive, entry in enumerate(info["drives"]):
        folder, date = entry["folder"], entry["date"]
        _, scene = drive_world(0, drive, 7, 3)
        moving = scene.moving
        assert moving.sum() == 3
        speeds = scene.motion[moving]
        assert np.all(speeds[:, 1:] == 0.0)
        same = (scene.box_min[moving, 1] + scene.box_max[moving, 1]) / 2 < 0
        assert np.all((speeds[same, 0] >= 1.45) & (speeds[same, 0] <= 1.8))
        assert np.all((speeds[~same, 0] <= -0.8) & (speeds[~same, 0] >= -1.4))
        K = calib.raw_projection(twin_moving / date, 2)[0][:, :3]
        poses = load_camera_poses(twin_moving, folder, "l")
        world_T_cam0 = drive_trajectory(0, drive, 7)
        cam2cam = calib.read_calib_file(twin_moving / date / "calib_cam_to_cam.txt")
        velo2cam = calib.read_calib_file(twin_moving / date / "calib_velo_to_cam.txt")
        rect_T_velo = np.eye(4)
        rect_T_velo[:3, :3] = cam2cam["R_rect_00"].reshape(3, 3) @ velo2cam["R"].reshape(3, 3)
        rect_T_velo[:3, 3] = cam2cam["R_rect_00"].reshape(3, 3) @ velo2cam["T"]
        rect_T_velo[0, 3] += 0.06
        for frame in (0, 3, 6):
            now = scene.at_frame(frame)
            np.testing.assert_allclose(
                now.box_min[moving] - scene.box_min[moving], frame * scene.motion[moving], atol=1e-12
            )
            np.testing.assert_array_equal(now.box_min[~moving], scene.box_min[~moving])
            mask = load_moving_mask(twin_moving, folder, frame, "l")
            depth = load_dense_depth(twin_moving, folder, frame, "l").astype(np.float64)
            v, u = np.nonzero(mask)
            points = np.linalg.inv(K) @ np.stack([u, v, np.ones_like(u)]).astype(np.float64) * depth[v, u]
            world_T_cam = world_T_cam0[frame] @ np.linalg.inv(rect_T_velo)
            assert np.allclose(poses[frame], np.linalg.inv(world_T_cam0[0] @ np.linalg.inv(rect_T_velo)) @ world_T_cam)
            world = (world_T_cam[:3, :3] @ points + world_T_cam[:3, 3:]).T

            def on_a_box(lo: np.ndarray, hi: np.ndarray, world: np.ndarray = world) -> np.ndarray:
                inside = np.all((world[:, None] > lo[None] - 1e-3) & (world[:, None] < hi[None] + 1e-3), axis=2)
                return inside.any(axis=1)

            assert len(world) > 0
            assert np.all(on_a_box(now.box_min[moving], now.box_max[moving]))
            if frame == 6:
                assert not np.any(on_a_box(scene.box_min[moving], scene.box_max[moving]))


def test_exposure_scales_the_images_only(twin_static: Path, tmp_path: Path) -> None:
    """With ``exposure=0.15`` every frame's images are the static ones times its gain (both cameras alike): away
    from clipping ``|exposed - g static| <= 0.5 + 0.5 g`` grey levels (both are rounded), gains within 1 +- 0.15,
    changing smoothly (< 0.6 x 0.15 per frame) and not constant; depth and scans are byte-identical."""
    root = generate_raw(tmp_path / "exposed", exposure=0.15, **{**TWIN, "n_drives": 3, "n_test_drives": 1})
    for drive in meta(root)["drives"][:2]:
        folder = drive["folder"]
        gains = load_exposure(root, folder)
        assert gains.shape == (7,)
        assert np.all(np.abs(gains - 1.0) <= 0.15) and gains.std() > 0.005
        assert np.all(np.abs(np.diff(gains)) < 0.6 * 0.15)
        for frame, gain in enumerate(gains):
            for cam in (2, 3):
                image = Path(folder) / f"image_0{cam}" / "data" / f"{frame:010d}.png"
                static, exposed = read_rgb(twin_static / image) * 255, read_rgb(root / image) * 255
                usable = (static > 20) & (static * gain < 250)
                assert usable.mean() > 0.6
                assert np.all(np.abs(exposed - gain * static)[usable] <= 0.5 + 0.5 * gain + 1e-9)
                ratio = exposed[usable].sum() / static[usable].sum()
                assert ratio == pytest.approx(gain, abs=0.005)
                depth = Path("synthetic_gt") / folder / f"depth_0{cam}" / f"{frame:010d}.npy"
                assert (root / depth).read_bytes() == (twin_static / depth).read_bytes()
            scan = Path(folder) / "velodyne_points" / "data" / f"{frame:010d}.bin"
            assert (root / scan).read_bytes() == (twin_static / scan).read_bytes()
    assert not (twin_static / "synthetic_gt" / meta(twin_static)["folders"][0] / "exposure.txt").exists()
    with pytest.raises(SyntheticDataError, match="exposure gains not found.*exposure=0"):
        load_exposure(twin_static, meta(twin_static)["folders"][0])
    with pytest.raises(SyntheticDataError, match="moving-car mask not found.*moving_cars=0"):
        load_moving_mask(twin_static, meta(twin_static)["folders"][0], 0)


def test_twin_arguments_are_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Dates outside 1-5 or above the drive count, no train/val drive left, negative cars, exposure outside
    [0, 0.5] fail with the argument's name; the command line passes the new flags through."""
    small = dict(height=16, width=32, n_frames=5, progress=False)
    cases = [
        (dict(n_dates=0), "n_dates must be >= 1"),
        (dict(n_dates=6, n_drives=6), "n_dates must be at most 5"),
        (dict(n_dates=3, n_drives=2), r"at most n_drives \(2\)"),
        (dict(n_test_drives=2, n_drives=2), "n_test_drives must be less than n_drives"),
        (dict(n_test_drives=0), "n_test_drives must be >= 1"),
        (dict(moving_cars=-1), "moving_cars must be >= 0"),
        (dict(exposure=0.6), r"exposure must be a number in \[0, 0.5\]"),
        (dict(exposure=-0.1), "exposure must be a number"),
        (dict(exposure=True), "exposure must be a number"),
    ]
    for extra, message in cases:
        with pytest.raises(SyntheticDataError, match=message):
            generate_raw(tmp_path / "x", **{**small, **extra})
    with pytest.raises(SyntheticDataError, match=r"at most n_sequences \(2\)"):
        generate_odom(tmp_path / "x", n_sequences=2, n_dates=3, **small)
    assert not (tmp_path / "x").exists()

    out = tmp_path / "cli"
    args = [
        "raw",
        "--out",
        str(out),
        "--height",
        "16",
        "--width",
        "32",
        "--drives",
        "3",
        "--frames",
        "5",
        "--dates",
        "3",
        "--test-drives",
        "2",
        "--moving-cars",
        "1",
        "--exposure",
        "0.1",
        "--workers",
        "1",
        "--no-progress",
    ]
    assert main(args) == 0
    info = meta(out)
    assert (info["n_dates"], info["n_test_drives"], info["moving_cars"], info["exposure"]) == (3, 2, 1, 0.1)
    assert [drive["date"] for drive in info["drives"]] == ["2011_09_26", "2011_09_28", "2011_09_29"]
    assert load_moving_mask(out, info["folders"][0], 4).shape == (16, 32)
    assert load_exposure(out, info["folders"][2]).shape == (5,)
    capsys.readouterr()
    assert main(["odom", "--out", str(tmp_path / "bad"), "--dates", "6", "--no-progress"]) == 2
    assert "n_dates must be at most 5" in capsys.readouterr().err


def test_ensure_synthetic_records_the_twin_settings(tmp_path: Path) -> None:
    """``ensure_synthetic`` passes dates/test_drives/moving_cars/exposure to the generator and records them; a
    folder recorded before those keys existed reads as one date (it matches ``dates: 1`` and is "generated
    with other settings" under ``dates: 2``); the config rejects impossible values by key."""
    from plgin_train.config import DataConfig, SyntheticConfig, load_config
    from plgin_train.data.build import ensure_synthetic
    from plgin_train.registry import ConfigError

    syn = SyntheticConfig(kind="raw", height=16, width=32, drives=3, frames=5, dates=2, test_drives=2, moving_cars=1)
    data = DataConfig(path=str(tmp_path / "data"), synthetic=syn)
    ensure_synthetic(data, progress=False)
    record = yaml.safe_load((tmp_path / "data" / "synthetic.yaml").read_text())
    assert record == {
        "kind": "raw",
        "height": 16,
        "width": 32,
        "drives": 3,
        "frames": 5,
        "seed": 0,
        "dates": 2,
        "test_drives": 2,
        "moving_cars": 1,
        "exposure": 0.0,
    }
    info = meta(tmp_path / "data")
    assert (info["n_dates"], info["n_test_drives"], info["moving_cars"]) == (2, 2, 1)
    ensure_synthetic(data, progress=False)  # same settings: nothing to do
    with pytest.raises(ConfigError, match="generated with .*'exposure': 0.0.*asks for .*'exposure': 0.1"):
        ensure_synthetic(DataConfig(path=data.path, synthetic=SyntheticConfig(**{**vars(syn), "exposure": 0.1})))
    # a record of the single-date generator (no new keys)
    legacy = {key: record[key] for key in ("kind", "height", "width", "drives", "frames", "seed")}
    (tmp_path / "data" / "synthetic.yaml").write_text(yaml.safe_dump(legacy))
    old = SyntheticConfig(kind="raw", height=16, width=32, drives=3, frames=5, dates=1)
    ensure_synthetic(DataConfig(path=data.path, synthetic=old), progress=False)
    with pytest.raises(ConfigError, match="'dates': 1.*asks for .*'dates': 2"):
        ensure_synthetic(DataConfig(path=data.path, synthetic=SyntheticConfig(**{**vars(old), "dates": 2})))
    for override, message in (
        ("data.synthetic.dates=6", "'data.synthetic.dates': must be at most 5"),
        ("data.synthetic.dates=0", "'data.synthetic.dates': must be at least 1"),
        ("data.synthetic.test_drives=3", "'data.synthetic.test_drives': must be less than"),
        ("data.synthetic.exposure=0.7", "'data.synthetic.exposure': must be in"),
        ("data.synthetic.moving_cars=-1", "'data.synthetic.moving_cars': must be"),
    ):
        with pytest.raises(ConfigError, match=message):
            load_config(None, ["data.synthetic.kind=raw", override], check_registries=False)
    assert load_config(None, check_registries=False).data.synthetic.dates == 2
