"""Data: KITTI raw / odometry datasets, splits, calibration and the synthetic KITTI-format generator.

Importing this package registers the datasets ``kitti_raw`` and ``kitti_odom`` (kitti.py).
"""

from plgin_train.data import kitti  # noqa: F401  (registration)
from plgin_train.data.build import DATASETS

__all__ = ["DATASETS"]
