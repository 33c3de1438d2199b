"""How far is monodepth2's warp on torch >= 1.3 from the exact one? Prints a markdown table (not a test).

monodepth2 normalises pixel coordinates by ``W - 1`` (the ``align_corners=True`` convention) and then calls
``grid_sample`` with the default, which is ``align_corners=False`` since torch 1.3: it samples column
``u W / (W - 1) - 0.5`` for column ``u`` (row likewise). This project samples column ``u`` exactly under either
``align_corners`` setting. One batch of the synthetic street at 192 x 640 (monodepth2's default size, frames
[0, -1, 1], 4 samples) is scored by ``monodepth2_photometric`` with the true depths and poses (``depth``
rows) and with a perturbed prediction (depth x 1.05, each pose moved by 0.5 degrees / 5 cm: ``perturbed``
rows), under three samplings: exact with ``align_corners: true`` (the default), exact with
``align_corners: false``, and monodepth2's (``(W - 1)`` normalisation, ``grid_sample`` with
``align_corners=False``, emulated by forcing the flag inside the warp). Printed: the loss, its relative
difference from the default and the auto-mask pixels that differ from the default's.

    python scripts/monodepth2_warp_offset.py [--threads 1]
"""

from __future__ import annotations

import argparse
from contextlib import contextmanager

import numpy as np
import torch

from plgin_train.data import synthetic
from plgin_train.data.synthetic.scene import drive_world
from plgin_train.geometry import camera
from plgin_train.geometry.pose import axis_angle_to_matrix, make_transform
from plgin_train.losses.photometric import ReprojectionLoss

HEIGHT, WIDTH = 192, 640
SKY_DEPTH_M = 80.0
FRAMES = (10, 20, 30, 40)


@contextmanager
def monodepth2_sampling():
    """``grid_sample`` inside the warp called with ``align_corners=False`` whatever the grid's normalisation."""
    original = camera.F.grid_sample

    def forced(*args, **kwargs):
        kwargs["align_corners"] = False
        return original(*args, **kwargs)

    camera.F.grid_sample = forced
    try:
        yield
    finally:
        camera.F.grid_sample = original


def build_batch(perturbed: bool) -> tuple[dict, dict]:
    calib = synthetic.make_calibration(HEIGHT, WIDTH)
    n_frames = max(FRAMES) + 2
    poses = synthetic.camera_world_poses(0, 1, n_frames, calib, 2)
    _, scene = drive_world(0, 1, n_frames)
    K = torch.eye(4, dtype=torch.float64)
    K[:3, :3] = torch.from_numpy(calib.K)
    images = {f: [] for f in (0, -1, 1)}
    depths, transforms = [], {f: [] for f in (-1, 1)}
    error = make_transform(
        axis_angle_to_matrix(torch.tensor([[0.0, np.deg2rad(0.5), 0.0]], dtype=torch.float64)),
        torch.tensor([[0.05, 0.0, 0.0]], dtype=torch.float64),
    )[0]
    for frame in FRAMES:
        for f in (0, -1, 1):
            rgb, depth = synthetic.render_view(scene, poses[frame + f], calib.K, HEIGHT, WIDTH, supersample=2)
            images[f].append(torch.from_numpy(rgb.astype(np.float64) / 255.0).permute(2, 0, 1))
            if f == 0:
                depths.append(torch.from_numpy(np.where(depth > 0, depth, SKY_DEPTH_M)).double()[None])
            else:
                true = torch.from_numpy(np.linalg.inv(poses[frame + f]) @ poses[frame])
                transforms[f].append(error @ true if perturbed else true)
    batch = {("color", f, 0): torch.stack(images[f]) for f in images}
    batch[("K", 0)] = K.expand(len(FRAMES), 4, 4).clone()
    batch[("inv_K", 0)] = torch.linalg.inv(batch[("K", 0)])
    depth = torch.stack(depths) * (1.05 if perturbed else 1.0)
    outputs = {("depth_full", 0, s): depth for s in range(4)}
    outputs.update({("T", 0, f): torch.stack(transforms[f]) for f in transforms})
    return batch, outputs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print("| prediction | sampling | loss | vs default | auto-mask pixels that differ |")
    print("|---|---|---|---|---|")
    for perturbed in (False, True):
        batch, outputs = build_batch(perturbed)
        results = {}
        for name, align, forced in (
            ("exact, align_corners true (default)", True, False),
            ("exact, align_corners false", False, False),
            ("monodepth2 on torch >= 1.3", True, True),
        ):
            torch.manual_seed(0)
            loss = ReprojectionLoss(align_corners=align)
            if forced:
                with monodepth2_sampling():
                    result = loss(batch, outputs)
            else:
                result = loss(batch, outputs)
            results[name] = result
            default = results["exact, align_corners true (default)"]
            value, reference = float(result["photometric"]), float(default["photometric"])
            flips = int((result["_automask"] != default["_automask"]).sum())
            total = default["_automask"].numel()
            print(
                f"| {'perturbed' if perturbed else 'true'} | {name} | {value:.10f} | "
                f"{100 * (value - reference) / reference:+.4f} % | {flips} of {total} ({100 * flips / total:.2f} %) |"
            )


if __name__ == "__main__":
    main()
