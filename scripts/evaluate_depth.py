"""Evaluate depth predictions on a KITTI split with the Eigen protocol.

``python scripts/evaluate_depth.py --data_path KITTI_RAW --split eigen (--checkpoint RUN_OR_FILE |
--pred_disps FILE.npy) [--gt FILE.npz] [--json OUT] [--post_process] [--save_pred FILE.npy]
[--no_median_scaling --scale_factor F] [--device auto|cpu|cuda] [--batch_size 16]``

The logic lives in :func:`plgin_train.eval.depth.main`.
"""

from plgin_train.eval.depth import main

if __name__ == "__main__":
    main()
