# PLG-IN Table 2 row "Zhou et al." (pose, 416x128, 5-frame snippets): zhou.yaml trained on KITTI odometry
# sequences 00-08 with sequence length 5 (PoseExpNet sees all 5 frames; 4 sources).
# 36,671 training samples = 9,167 steps per epoch at batch 4: 22 epochs capped at 200,000 steps (~21.8 epochs).
# Pose evaluation (ATE on 09 and 10): python scripts/evaluate_pose.py --data_path data/kitti_odom --sequence 09
#   --checkpoint runs/zhou_odom
base: zhou.yaml
data:
  dataset: kitti_odom
  path: data/kitti_odom
  split: odom
  frame_ids: [0, -2, -1, 1, 2]
train:
  epochs: 22
  max_steps: 200000
output:
  dir: runs/zhou_odom
