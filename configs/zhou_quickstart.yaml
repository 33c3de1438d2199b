# Zhou et al. (SfMLearner) on the quickstart's synthetic data: 320x96, batch 4, 300 steps on 2 CPU cores, then
# evaluated on the synthetic test drive next to the constant-depth baseline (same data and length as
# quickstart.yaml). One change from zhou.yaml: the second-order smoothness weight is 0.01 instead of the
# paper's 0.5. From scratch, 0.5 on the raw disparity (values 5-10 here) dominates the early loss (several
# times the view-synthesis term at the first step) and DispNet settles on one input-independent map, which
# scores as the constant map does (docs/results.md). KITTI runs (~200k steps) keep zhou.yaml's 0.5.
base: zhou.yaml
data:
  path: data/synthetic_raw
  split: data/synthetic_raw/splits
  png: true
  height: 96
  width: 320
  gt_depth_source: camera_z
  gt_rounding: round
  synthetic: {kind: raw, height: 192, width: 640, drives: 3, frames: 60, seed: 0}
losses:
  - {name: view_synthesis_l1, weight: 1.0, use_explainability: true, out_of_view: mid_grey}
  - {name: explainability, weight: 0.2}
  - {name: second_order_smoothness, weight: 0.01}
train:
  epochs: 20
  max_steps: 300
  num_workers: 2
val:
  max_batches: 10
eval:
  after_training: true
  split: data/synthetic_raw/splits
output:
  dir: runs/zhou_quickstart
  log_every: 25
  image_every: 100
