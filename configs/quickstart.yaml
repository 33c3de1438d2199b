# The main job on the embedded default: monodepth2 (ResNet18, from scratch) on synthetic KITTI-format data,
# generated on first use into data/synthetic_raw, trained for a few minutes on 2 CPU cores, then evaluated
# on the synthetic test drive (Eigen protocol against the projected synthetic Velodyne scans).
base: monodepth2.yaml
data:
  path: data/synthetic_raw
  split: data/synthetic_raw/splits
  png: true
  # 192x64 for 600 steps rather than 320x96 for 300: about the same CPU time, and from scratch the network
  # gains more from steps than from pixels (docs/results.md).
  height: 64
  width: 192
  gt_depth_source: camera_z
  gt_rounding: round
  synthetic: {kind: raw, height: 192, width: 640, drives: 3, frames: 60, seed: 0, dates: 2}
# The model is monodepth2.yaml's, depth range [0.1, 100] included: with [0.01, 10] the initial depth (~0.02 at
# sigmoid 0.5) is out of proportion with the pose decoder's ~1e-3 translations, and a run can saturate at
# max_depth, where the sigmoid's gradient vanishes (docs/results.md). From scratch (monodepth2.yaml starts from
# ImageNet), so that the quickstart runs offline.
model:
  depth: {pretrained: null}
  pose: {pretrained: null}
losses:
  # monodepth2's losses without auto-masking: the synthetic asphalt's texture is low-contrast, so where the
  # near road is predicted too close the unwarped source matches the target better than the warp, the identity
  # term wins the per-pixel minimum and the pixel gets no photometric gradient to correct it; a run can lock
  # into a wrong depth that way (docs/results.md). The KITTI configs keep auto-masking, as monodepth2 does.
  - {name: monodepth2_photometric, weight: 1.0, ssim_weight: 0.85, automask: false, avg_reprojection: false}
  - {name: edge_aware_smoothness, weight: 1.0e-3}
train:
  batch_size: 4
  epochs: 1000  # max_steps decides the length whatever the dataset's size
  max_steps: 600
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
