"""How much do the out-of-view rules of Zhou et al.'s view synthesis differ? Prints markdown tables (not a test).

Three consecutive frames of the synthetic street (true depths, sky at 80 m) at 128 x 416, rendered at each of
the 4 pyramid scales with K / 2^s; the poses are the true relative poses times a small error (0.5 degrees,
5 cm), so the photometric term has a gradient, as in training. Per scale and summed over the two sources, the
L1 term of ``view_synthesis_l1`` (images in [-1, 1], i.e. ``pixel_scale`` 2, no mask) under three rules for
the target pixels whose projection ``(u, v)`` leaves the source image:

* here: valid where ``-0.5 <= u <= W - 0.5`` and ``-0.5 <= v <= H - 0.5`` (border-padded samples in the
  half-pixel band outside the border pixel centres), invalid pixels excluded (``out_of_view: exclude``) or
  given the error of a mid-grey sample (``mid_grey``, the default);
* the PyTorch port: valid where ``0 <= u <= W - 1`` and ``0 <= v <= H - 1``, invalid pixels excluded;
* the TF original's sampler: a sample where ``0 <= u < W - 1`` and ``0 <= v < H - 1``, 0 on its [-1, 1]
  images (mid grey) with no gradient elsewhere.

Printed: the share of target pixels in the band (valid here, not in the port), the relative difference of the
value and of the pose gradient (the 4 x 4 matrices of both sources) between this project's rule and the port's,
and the cosine of the explainability-mask gradient (the per-pixel error) of ``mid_grey`` and of ``exclude``
with the TF original's.

    python scripts/zhou_border_band.py [--frame 10] [--threads 1]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
import torch.nn.functional as F

from plgin_train.data import synthetic
from plgin_train.data.synthetic.scene import drive_world
from plgin_train.geometry.camera import backproject, pixels_to_grid, project, transform_points
from plgin_train.geometry.pose import axis_angle_to_matrix, make_transform

HEIGHT, WIDTH = 128, 416
SKY_DEPTH_M = 80.0


def render(scene, world_T_cam: np.ndarray, scale: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(1, 3, h, w) image in [0, 1], (1, 1, h, w) depth and (1, 3, 3) K at pyramid scale ``scale``."""
    height, width = HEIGHT >> scale, WIDTH >> scale
    calib = synthetic.make_calibration(height, width)
    rgb, depth = synthetic.render_view(scene, world_T_cam, calib.K, height, width, supersample=2)
    depth = np.where(depth > 0, depth, SKY_DEPTH_M)
    image = torch.from_numpy(rgb.astype(np.float64) / 255.0).permute(2, 0, 1)[None]
    return image, torch.from_numpy(depth).double()[None, None], torch.from_numpy(calib.K)[None]


def per_pixel_terms(target, source, depth, K, pose):
    """Per-pixel errors (1, 1, h, w) on [-1, 1] images under each rule, and the band mask."""
    height, width = source.shape[-2:]
    points = transform_points(pose, backproject(depth, torch.linalg.inv(K)))
    pixels, z = project(points, K)
    grid = pixels_to_grid(pixels, height, width, True)
    warped = F.grid_sample(source, grid, mode="bilinear", padding_mode="border", align_corners=True)
    u, v = pixels[:, :1], pixels[:, 1:]
    front = z > 0
    here = ((u >= -0.5) & (u <= width - 0.5) & (v >= -0.5) & (v <= height - 0.5) & front).double()
    port = ((u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1) & front).double()
    original = ((u >= 0) & (u < width - 1) & (v >= 0) & (v < height - 1)).double()
    error = 2 * (warped - target).abs().mean(1, keepdim=True)
    grey = 2 * (0.5 - target).abs().mean(1, keepdim=True)
    return {
        "exclude": error * here,
        "mid_grey": error * here + grey * (1 - here),
        "port": error * port,
        "original": error * original + grey * (1 - original),
        "band": here * (1 - port),
    }


def cosine(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a * b).sum() / (a.norm() * b.norm()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frame", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    calib = synthetic.make_calibration(HEIGHT, WIDTH)
    poses = synthetic.camera_world_poses(0, 1, args.frame + 2, calib, 2)
    _, scene = drive_world(0, 1, args.frame + 2)
    frames = {f: poses[args.frame + f] for f in (-1, 0, 1)}
    error = make_transform(
        axis_angle_to_matrix(torch.tensor([[0.0, np.deg2rad(0.5), 0.0]], dtype=torch.float64)),
        torch.tensor([[0.05, 0.0, 0.0]], dtype=torch.float64),
    )
    print(
        "| scale | size | band pixels (share) | value: here / port, rel. diff | pose gradient rel. diff "
        "| mask-gradient cosine with the TF original: mid_grey / exclude |"
    )
    print("|---|---|---|---|---|---|")
    for scale in range(4):
        images, depths, K = {}, {}, None
        for f, world_T_cam in frames.items():
            images[f], depths[f], K = render(scene, world_T_cam, scale)
        values, pose_grads, errors = {}, {}, {}
        band = 0.0
        for rule in ("exclude", "port", "mid_grey", "original"):
            total = 0.0
            grads, per_pixel = [], []
            for f in (-1, 1):
                true = torch.from_numpy(np.linalg.inv(frames[f]) @ frames[0])[None]  # ("T", 0, f)
                pose = (error @ true).requires_grad_()
                terms = per_pixel_terms(images[0], images[f], depths[0], K, pose)
                term = terms[rule].mean()
                term.backward()
                total += float(term.detach())
                grads.append(pose.grad.flatten())
                per_pixel.append(terms[rule].detach().flatten())
                if rule == "exclude":
                    band += float(terms["band"].mean()) / 2
            values[rule], pose_grads[rule], errors[rule] = total, torch.cat(grads), torch.cat(per_pixel)
        relative_value = (values["exclude"] - values["port"]) / values["port"]
        relative_grad = float((pose_grads["exclude"] - pose_grads["port"]).norm() / pose_grads["port"].norm())
        print(
            f"| {scale} | {HEIGHT >> scale} x {WIDTH >> scale} | {100 * band:.2f} % (1 in {1 / band:.0f}) "
            f"| {values['exclude']:.4f} / {values['port']:.4f}, {100 * relative_value:+.2f} % "
            f"| {100 * relative_grad:.1f} % "
            f"| {cosine(errors['mid_grey'], errors['original']):.4f} "
            f"/ {cosine(errors['exclude'], errors['original']):.4f} |"
        )


if __name__ == "__main__":
    main()
