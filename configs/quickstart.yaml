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
