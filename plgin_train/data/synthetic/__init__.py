"""Synthetic KITTI-format data: a procedural street rendered into the exact raw and odometry layouts.

``python -m plgin_train.data.synthetic {raw,odom} --out DIR [--height 192 --width 640 --drives 3 --frames 60
--dates 2 --test-drives 1 --moving-cars 0 --exposure 0 --seed 0 --workers 2]`` ray-casts a street (textured
ground plane, building facades, parked cars, poles, hedges, sky) from a vehicle driving ~1 m per frame with
gentle yaw oscillations, and writes:

raw (``generate_raw``)::

    DIR/<date>/calib_cam_to_cam.txt, calib_velo_to_cam.txt, calib_imu_to_velo.txt     (one set per date)
    DIR/<date>/<date>_drive_<NNNN>_sync/image_02/data/<frame:010d>.png   (and image_03)
    DIR/<date>/<date>_drive_<NNNN>_sync/image_0{2,3}/timestamps.txt
    DIR/<date>/<date>_drive_<NNNN>_sync/velodyne_points/data/<frame:010d>.bin, timestamps.txt
    DIR/splits/{train,val,test}_files.txt            (test = the last n_test_drives drives)
    DIR/synthetic_gt/<date>/<date>_drive_<NNNN>_sync/depth_0{2,3}/<frame:010d>.npy, poses_0{2,3}.txt
    DIR/synthetic_gt/<date>/<date>_drive_<NNNN>_sync/moving_0{2,3}/<frame:010d>.png   (moving_cars > 0)
    DIR/synthetic_gt/<date>/<date>_drive_<NNNN>_sync/exposure.txt                     (exposure > 0)

odometry (``generate_odom``)::

    DIR/sequences/<NN>/image_{2,3}/<frame:06d>.png, calib.txt (P0..P3, Tr), times.txt
    DIR/poses/<NN>.txt                              (rectified camera 0 poses, KITTI convention)
    DIR/splits/{train,val}_files.txt, test_files_<NN>.txt   (one per test sequence, the last n_test_drives)
    DIR/synthetic_gt/<NN>/depth_{2,3}/<frame:06d>.npy, poses_{2,3}.txt
    DIR/synthetic_gt/<NN>/moving_{2,3}/<frame:06d>.png, exposure.txt   (as for raw)

Both also write ``DIR/synthetic_gt/meta.json``: the generation parameters, the dates with their image sizes
(``sizes``) and, per drive or sequence (``drives``), its folder, date, height and width. No ``oxts`` is written.

Dates and sizes (the KITTI twin): like KITTI raw, whose splits mix five recording dates with five image
sizes, the drives are spread over ``n_dates`` (1-5, default 2) dates taken in the order of :data:`DATES`
(2011_09_26 1242x375, 2011_09_28 1224x370, 2011_09_29 1238x374, 2011_09_30 1226x370, 2011_10_03
1241x376): drive k (0-based; folder number k + 1, numbered across dates) is on date ``k mod n_dates``, so
train, val and test lines mix dates and sizes (val gets at least one line of every train date). ``height``
and ``width`` are the 2011_09_26 size; date d's images are ``round(H_d height / 375)`` x
``round(W_d width / 1242)`` (:func:`date_size`; e.g. 640x192 gives 2011_09_28 631x189). Odometry sequence
k has the date, size and calib.txt of raw drive k + 1 (KITTI's sequences come from several dates too:
00-02 2011_10_03, 03 2011_09_26, 04-10 2011_09_30). ``n_dates=1`` is the single-date, single-size layout,
byte for byte the same as before dates existed (only meta.json has more keys).

Geometry follows KITTI exactly. Frames: *world* (x forward along the street, y left, z up, ground z = 0);
*Velodyne* = vehicle frame (x forward, y left, z up, 1.73 m above the ground); *camera 0* (unrectified,
x right, y down, z forward) with ``X_cam0 = [R|T]_velo2cam X_velo``; *rectified camera 0* with
``X_rect = R_rect_00 X_cam0`` (a 0.46 deg rotation, so code that skips it is off by ~1 px per 120 px of focal
length); rectified colour camera c with ``X_c = X_rect + (b_c, 0, 0)``, i.e.
``P_rect_0c = K [I | (b_c, 0, 0)]`` with b_2 = +0.06 m and b_3 = -0.48 m (camera 3 is 0.54 m right of
camera 2). A world point projects to camera c by ``P_rect_0c R_rect_00 [R|T]_velo2cam X_velo``. The
intrinsics of each date are its KITTI ``P_rect_02`` focal length and principal point (2011_09_26:
f = 721.5377, cx = 609.5593, cy = 172.854 at 1242x375; :data:`KITTI_DATES`) scaled to the date's size, with
pixel centres at integer coordinates; the extrinsics (baselines, ``R_rect_00``, Velodyne to camera) are the
same for every date. The calibration does not depend on the seed.

Ground truth: the dense depth is the z coordinate (along the optical axis) of rectified colour camera c at
each pixel centre, float32 metres; **sky pixels hold 0 ("no depth")**. Camera poses are 4x4
``cam_c(frame 0) <- cam_c(frame i)`` transforms written as 12 numbers per line like KITTI's
``poses/NN.txt``. Velodyne scans are instantaneous (no rolling-scan distortion): 64 beams from +2 to -24.8
deg, 0.4 deg azimuth steps over 360 deg, returns within 80 m, reflectance = surface albedo. Loaders:
:func:`load_dense_depth`, :func:`load_camera_poses`, :func:`load_moving_mask`, :func:`load_exposure`.

Optional hardness, off by default and deterministic from the seed (each has its own random stream, so the
static street and the vehicle's motion stay the same whether it is on or off):

* ``moving_cars=N``: N cars per drive drive along the street at constant speed (:func:`add_moving_cars`):
  cars in the ego lane ahead, faster than the ego vehicle, and oncoming cars in the other lane. Images, depth
  and scans show every box at its frame's position (exactly: the same ray caster), and textures move with
  the cars. ``moving_0c/<frame>.png`` (uint8, 255 = moving) marks the pixels whose centre ray, the ray of
  the dense depth, hits a moving car first.
* ``exposure=A`` (0 < A <= 0.5): the images of frame i are multiplied by a gain ``1 + A w_i`` before
  quantisation (clipped at white), ``w_i`` a smooth random wave in [-1, 1] (:func:`exposure_gains`), the same
  for both colour cameras; ``exposure.txt`` holds one gain per frame. Depth and scans are unchanged.

Modules: ``scene.py`` (dates and calibration, trajectory, scene layout and moving cars, exposure, textures),
``raycast.py`` (camera views and Velodyne scans), ``writers.py`` (the KITTI layouts, split files, ground
truth and its loaders), ``cli.py`` (the command line).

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
