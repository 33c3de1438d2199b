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

Modules: ``scene.py`` (calibration, trajectory, scene layout, textures), ``raycast.py`` (camera views and
Velodyne scans), ``writers.py`` (the KITTI layouts, split files, ground truth and its loaders), ``cli.py`` (the
command line).

Textures are deterministic functions of world coordinates (a surface point has the same colour in every
frame), shaded per face with a fixed sun (Lambertian), band-limited by the pixel footprint and rendered
with 2x2 supersampling so that they do not alias. Odometry sequence k shows the same street and motion as
raw drive k + 1 for the same seed and frame count (like KITTI's odometry sequences, which are raw drives).
"""

from plgin_train.data.synthetic.cli import main
from plgin_train.data.synthetic.raycast import render_view, render_view_hits, scan_velodyne
from plgin_train.data.synthetic.scene import (
    BASELINES,
    DATE,
    DATES,
    FPS,
    KITTI_CX,
    KITTI_CY,
    KITTI_DATES,
    KITTI_FOCAL,
    KITTI_HEIGHT,
    KITTI_WIDTH,
    SKY_DEPTH,
    SPLIT_MARGIN,
    VELO_HEIGHT,
    VELO_MAX_RANGE,
    Calibration,
    Scene,
    SyntheticDataError,
    add_moving_cars,
    build_scene,
    date_size,
    drive_trajectory,
    exposure_gains,
    make_calibration,
    rotation_from_rotvec,
)
from plgin_train.data.synthetic.writers import (
    MAX_EXPOSURE,
    camera_world_poses,
    generate_odom,
    generate_raw,
    load_camera_poses,
    load_dense_depth,
    load_exposure,
    load_moving_mask,
    relative_poses,
    write_odometry_calibration,
    write_raw_calibration,
)

__all__ = [
    "BASELINES",
    "DATE",
    "DATES",
    "FPS",
    "KITTI_CX",
    "KITTI_CY",
    "KITTI_DATES",
    "KITTI_FOCAL",
    "KITTI_HEIGHT",
    "KITTI_WIDTH",
    "MAX_EXPOSURE",
    "SKY_DEPTH",
    "SPLIT_MARGIN",
    "VELO_HEIGHT",
    "VELO_MAX_RANGE",
    "Calibration",
    "Scene",
    "SyntheticDataError",
    "add_moving_cars",
    "build_scene",
    "camera_world_poses",
    "date_size",
    "drive_trajectory",
    "exposure_gains",
    "generate_odom",
    "generate_raw",
    "load_camera_poses",
    "load_dense_depth",
    "load_exposure",
    "load_moving_mask",
    "main",
    "make_calibration",
    "relative_poses",
    "render_view",
    "render_view_hits",
    "rotation_from_rotvec",
    "scan_velodyne",
    "write_odometry_calibration",
    "write_raw_calibration",
]
