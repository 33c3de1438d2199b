"""Data: KITTI raw / odometry datasets, splits, calibration and the synthetic KITTI-format generator."""

from plgin_train.data.build import DATASETS

__all__ = ["DATASETS"]
