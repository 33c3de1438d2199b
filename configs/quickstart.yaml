# The main job on the embedded default: monodepth2 (ResNet18, from scratch) on synthetic KITTI-format data,
# generated on first use into data/synthetic_raw, trained for a few minutes on 2 CPU cores, then evaluated
# on the synthetic test drive (Eigen protocol against the projected synthetic Velodyne scans).
base: monodepth2.yaml
data:
  path: data/synthetic_raw
  split: data/synthetic_raw/splits
  png: true
  height: 96
  width: 320
  gt_depth_source: camera_z
  gt_rounding: round
  synthetic: {kind: raw, height: 192, width: 640, drives: 3, frames: 60, seed: 0}
model:
  # From scratch, the pose decoder's 0.01 output scaling keeps early translations near 0.01 units, so the
  # depth scale the network settles on in a short run is ~0.1-1 and monodepth2's range [0.1, 100] clips the
  # near pixels at min_depth (measured: 10 % of test pixels at the floor after 460 steps, Abs Rel worse than
  # a constant map). The same 1000:1 range shifted to [0.01, 10] removes the clipping; the evaluation is
  # median-scaled, so the absolute range does not matter. Long runs on KITTI keep monodepth2's [0.1, 100].
  depth: {min_depth: 0.01, max_depth: 10.0}
losses:
  # monodepth2's losses without auto-masking. On this data auto-masking locked one seed in 5 into a wrong depth
  # (README, Seeds): the synthetic asphalt's texture is low-contrast, so where the near road is predicted too
  # close the unwarped source matches the target better than the warp, the identity term wins the per-pixel
  # minimum and the pixel gets no photometric gradient to correct it (measured: seed 1, Abs Rel 0.633 with it,
  # 0.211 without; seed 0 0.247 -> 0.215). The KITTI configs keep auto-masking, as monodepth2 does.
  - {name: monodepth2_photometric, weight: 1.0, ssim_weight: 0.85, automask: false, avg_reprojection: false}
  - {name: edge_aware_smoothness, weight: 1.0e-3}
train:
  batch_size: 4
  epochs: 20
  max_steps: 300
  num_workers: 2
  scheduler_step: 0
val:
  max_batches: 10
eval:
  after_training: true
  split: data/synthetic_raw/splits
output:
  dir: runs/quickstart
  log_every: 25
  image_every: 100
