"""Does subsampling the clouds change vid2depth's ICP terms? Prints a markdown table (not a test).

Two consecutive frames of the synthetic street (true depths, sky at 80 m) at 128 x 416 and its 4 pyramid
scales; the ego-motion is the true relative pose times a small error (0.5 degrees, 5 cm), so ICP has a
correction to find, as in training. For each scale the correction 6-vector ``T'`` and the residual term are
computed with every pixel (vid2depth's density, ``n_c = n_r = 1``) and with the 4 x 4 grid at each of its 16
offsets; the table gives their sizes, the relative difference of ``T'`` and the time per ICP call.

    python scripts/icp_density.py [--frame 10] [--grid 4] [--threads 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from plgin_train.data import synthetic
from plgin_train.data.synthetic.scene import drive_world
from plgin_train.geometry.camera import backproject
from plgin_train.geometry.pose import axis_angle_to_matrix, make_transform
from plgin_train.losses.common import sample_grid
from plgin_train.losses.icp import icp, icp_consistency, vid2depth_transform_vector

HEIGHT, WIDTH = 128, 416
SKY_DEPTH_M = 80.0


def render_depth(scene: synthetic.Scene, world_T_cam: np.ndarray, scale: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(1, 1, h, w) depth of the view at pyramid scale ``scale`` and the (1, 3, 3) inverse intrinsics."""
    calib = synthetic.make_calibration(HEIGHT >> scale, WIDTH >> scale)
    _, depth = synthetic.render_view(scene, world_T_cam, calib.K, HEIGHT >> scale, WIDTH >> scale, supersample=1)
    depth = np.where(depth > 0, depth, SKY_DEPTH_M)
    inv_K = torch.linalg.inv(torch.from_numpy(calib.K))[None]
    return torch.from_numpy(depth).double()[None, None], inv_K


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frame", type=int, default=10)
    parser.add_argument("--grid", type=int, default=4)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    calib = synthetic.make_calibration(HEIGHT, WIDTH)
    poses = synthetic.camera_world_poses(0, 1, args.frame + 2, calib, 2)
    _, scene = drive_world(0, 1, args.frame + 2)
    world_T_0, world_T_1 = poses[args.frame], poses[args.frame + 1]
    true = torch.from_numpy(np.linalg.inv(world_T_1) @ world_T_0)[None]  # ("T", 0, 1): camera 0 -> camera 1
    error = make_transform(
        axis_angle_to_matrix(torch.tensor([[0.0, np.deg2rad(0.5), 0.0]], dtype=torch.float64)),
        torch.tensor([[0.05, 0.0, 0.0]], dtype=torch.float64),
    )
    ego = error @ true
    print(
        "| scale | points (every pixel / grid) | mean abs T' every pixel "
        "| mean abs T' grid (16 offsets: mean, min-max) "
        "| rel. diff of T' (mean) | residual term every pixel / grid | s per ICP call every pixel / grid |"
    )
    print("|---|---|---|---|---|---|---|")
    for scale in range(4):
        depth_0, inv_K = render_depth(scene, world_T_0, scale)
        depth_1, _ = render_depth(scene, world_T_1, scale)
        cloud_0, cloud_1 = backproject(depth_0, inv_K), backproject(depth_1, inv_K)
        start = time.perf_counter()
        dense_terms = icp_consistency(cloud_0.flatten(2).transpose(1, 2), cloud_1.flatten(2).transpose(1, 2), ego)
        dense_time = time.perf_counter() - start
        moved = cloud_0.flatten(2).transpose(1, 2) @ ego[:, :3, :3].transpose(1, 2) + ego[:, :3, 3]
        dense_xi = vid2depth_transform_vector(icp(moved, cloud_1.flatten(2).transpose(1, 2))[0])
        sizes, diffs, residuals, times = [], [], [], []
        for m_c in range(args.grid):
            for m_r in range(args.grid):
                sub_0 = sample_grid(cloud_0, args.grid, args.grid, m_c, m_r).transpose(1, 2)
                sub_1 = sample_grid(cloud_1, args.grid, args.grid, m_c, m_r).transpose(1, 2)
                start = time.perf_counter()
                terms = icp_consistency(sub_0, sub_1, ego)
                times.append(time.perf_counter() - start)
                moved = sub_0 @ ego[:, :3, :3].transpose(1, 2) + ego[:, :3, 3]
                xi = vid2depth_transform_vector(icp(moved, sub_1)[0])
                sizes.append(terms[0].item())
                residuals.append(terms[1].item())
                diffs.append(((xi - dense_xi).norm() / dense_xi.norm()).item())
        points = f"{cloud_0[0, 0].numel()} / {sample_grid(cloud_0, args.grid, args.grid, 0, 0).shape[-1]}"
        print(
            f"| {scale} | {points} | {dense_terms[0].item():.2e} "
            f"| {np.mean(sizes):.2e} ({min(sizes):.2e}-{max(sizes):.2e}) "
            f"| {np.mean(diffs):.0%} | {dense_terms[1].item():.3f} / {np.mean(residuals):.3f} "
            f"| {dense_time:.2f} / {np.mean(times):.3f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
