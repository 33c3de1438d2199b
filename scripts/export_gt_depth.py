"""Export a split's sparse ground-truth depth maps from KITTI raw Velodyne scans.

``python scripts/export_gt_depth.py --data_path KITTI_RAW --split eigen [--out FILE]
[--depth_source lidar_x|camera_z] [--rounding monodepth2|round]``

The defaults (``lidar_x``, ``monodepth2``) reproduce the legacy Eigen ground truth behind published numbers;
``camera_z`` with ``round`` gives geometrically correct depth (see ``plgin_train/eval/gt_export.py``).
The logic lives in :func:`plgin_train.eval.gt_export.main` (also ``plgin-train export_gt_depth``).
"""

from plgin_train.eval.gt_export import main

if __name__ == "__main__":
    main()
