"""Export a split's sparse ground-truth depth maps from KITTI raw Velodyne scans or depth-annotated PNGs.

``python scripts/export_gt_depth.py --data_path KITTI_RAW --split eigen [--out FILE]
[--depth_source lidar_x|camera_z|annotated] [--rounding monodepth2|round]``

The defaults (``lidar_x``, ``monodepth2``) reproduce the legacy Eigen ground truth behind published numbers;
``camera_z`` with ``round`` gives geometrically correct depth; ``annotated`` (the default of
``--split eigen_benchmark``) reads KITTI's improved ground truth, the 16-bit PNGs under each drive's
``proj_depth/groundtruth/image_02`` (value / 256), as monodepth2 does (see ``plgin_train/eval/gt_export.py``).
The logic lives in :func:`plgin_train.eval.gt_export.main` (also ``plgin-train export_gt_depth``).
"""

from plgin_train.eval.gt_export import main

if __name__ == "__main__":
    main()
