"""Data: KITTI raw / odometry datasets, splits, calibration and the synthetic KITTI-format generator."""
