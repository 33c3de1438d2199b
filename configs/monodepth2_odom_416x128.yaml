# PLG-IN Table 2 row "monodepth2", 416x128 (pose, pairwise): monodepth2_416x128.yaml trained on KITTI odometry
# sequences 00-08 (monodepth2's odom split), frames [0, -1, 1].
# Pose evaluation: python scripts/evaluate_pose.py --data_path data/kitti_odom --sequence 09
#   --checkpoint runs/monodepth2_odom_416x128
base: monodepth2_416x128.yaml
data:
  dataset: kitti_odom
  path: data/kitti_odom
  split: odom
output:
  dir: runs/monodepth2_odom_416x128
