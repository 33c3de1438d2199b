# Zhou et al. (SfMLearner) on the quickstart's synthetic data: 320x96, batch 4, 300 steps on 2 CPU cores, then
# evaluated on the synthetic test drive next to the constant-depth baseline (same data and length as
# quickstart.yaml). One change from zhou.yaml: the second-order smoothness weight is 0.01 instead of the
# paper's 0.5. From scratch, 0.5 on the raw disparity (values 5-10 here) dominates the early loss (step 1:
# smoothness 4.0 against view synthesis 0.38, with the L1 on [-1, 1] images as the references) and DispNet
# settles on one input-independent map: measured again with the references' L1 scale (pixel_scale 2) and the
# corrected test-time depth, after 23 steps every test image gets the same disparity pattern (relative
# spatial std 0.043-0.045 on every image, 1 % variation across images) and Abs Rel 0.442 equals the constant
# map's; the same after 46 and 92 steps (README, Zhou table). 0.01 was chosen when the L1 was on [0, 1]
# images (Abs Rel 0.285 after 300 steps then) and has not been re-run at 300 steps with the references'
# scale. KITTI runs (~200k steps) keep zhou.yaml's 0.5.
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
