"""Evaluate depth predictions on a KITTI split with the Eigen protocol.

``python scripts/evaluate_depth.py --data_path KITTI_RAW --split eigen (--checkpoint RUN_OR_FILE |
--pred_disps FILE.npy) [--gt FILE.npz] [--depth_source lidar_x|camera_z|annotated] [--json OUT] [--post_process]
[--save_pred FILE.npy] [--no_median_scaling --scale_factor F] [--device auto|cpu|cuda] [--batch_size 16]``

Disparities are ``1 / depth``; for a checkpoint, ``1 / disp_to_depth`` of its depth network (monodepth2's
scaled disparity), which is also what ``--save_pred`` writes. ``--depth_source annotated`` (the default of
``--split eigen_benchmark``) scores KITTI's depth-annotated PNGs without the Garg crop, as monodepth2 does.

The logic lives in :func:`plgin_train.eval.depth.main`.
"""

from plgin_train.eval.depth import main

if __name__ == "__main__":
    main()
