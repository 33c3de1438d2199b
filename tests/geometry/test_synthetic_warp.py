"""``geometry.camera.warp_image`` on real frames: the synthetic data warped with its true depth and pose.

The generator's own check (tests/data/test_synthetic.py, a plain numpy warp) measures on these fixtures a
mean abs RGB error of ~0.025 for the true depth against ~0.077 unwarped and ~0.043 with depth x1.5. The same
numbers must come out of the framework's geometry fed by the framework's dataset (K from the calibration,
scaled to the image size), which checks the whole chain: calibration -> intrinsics -> back-projection ->
pose convention -> projection -> grid_sample normalisation.
"""

from __future__ import annotations

import numpy as np
import torch

from plgin_train.data.kitti import KittiRawDataset
from plgin_train.data.synthetic import DATE, load_camera_poses, load_dense_depth
from plgin_train.geometry.camera import warp_image

DRIVE = f"{DATE}/{DATE}_drive_0001_sync"


def test_true_depth_and_pose_reconstruct_frames_and_wrong_scale_does_not(synthetic_raw_root):
    lines = [f"{DRIVE} {frame:010d} l" for frame in range(2, 10)]
    dataset = KittiRawDataset(
        root=str(synthetic_raw_root), filenames=lines, height=64, width=192, frame_ids=[0, 1], scales=[0], png=True
    )
    poses = torch.from_numpy(load_camera_poses(synthetic_raw_root, DRIVE, "l"))  # cam(0) <- cam(i)
    errors = {"true": [], "identity": [], "x1.5": []}
    for index, frame in enumerate(range(2, 10)):
        item = dataset[index]
        target, source = item[("color", 0, 0)][None], item[("color", 1, 0)][None]
        K, inv_K = item[("K", 0)][None], item[("inv_K", 0)][None]
        depth = torch.from_numpy(load_dense_depth(synthetic_raw_root, DRIVE, frame, "l"))[None, None]
        # T_{0->1}: target (frame t) points into the source camera (frame t+1) = inv(P_{t+1}) @ P_t
        T = (torch.linalg.inv(poses[frame + 1]) @ poses[frame]).float()[None]
        has_depth = depth > 0
        for name, d, pose in [("true", depth, T), ("identity", depth, torch.eye(4)[None]), ("x1.5", depth * 1.5, T)]:
            warped, valid = warp_image(source, d.clamp(min=1e-3), pose, K, inv_K, align_corners=True)
            mask = (valid > 0) & has_depth
            errors[name].append(((warped - target).abs().mean(1, keepdim=True)[mask]).mean().item())
    mean = {k: float(np.mean(v)) for k, v in errors.items()}
    assert mean["true"] < 0.035, mean
    assert mean["true"] < 0.5 * mean["identity"], mean
    assert mean["x1.5"] > 1.4 * mean["true"], mean
