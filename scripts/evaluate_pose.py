"""Evaluate ego-motion on a KITTI odometry sequence (ATE over 5-frame snippets).

``python scripts/evaluate_pose.py --data_path KITTI_ODOM --sequence 09 (--checkpoint RUN_OR_FILE |
--pred_poses FILE.npy) [--json OUT] [--device auto|cpu|cuda]``

The logic lives in :func:`plgin_train.eval.pose.main`.
"""

from plgin_train.eval.pose import main

if __name__ == "__main__":
    main()
