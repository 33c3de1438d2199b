# Zhou et al. 2017 (SfMLearner), PLG-IN Table 1 row "Zhou et al.", 416x128 (every difference from
# tinghuiz/SfMLearner and SfmLearner-Pytorch is listed in FIDELITY.md):
# DispNet + PoseExpNet with explainability masks, 4-scale L1 view synthesis (explainability-masked) on images in
# [-1, 1] as both references (view_synthesis_l1's pixel_scale 2, the default: twice the [0, 1] difference),
# out-of-view pixels given the error of a mid-grey sample (the TF original's 0 on [-1, 1] images: it trains the
# explainability mask there, not depth or pose), explainability regulariser 0.2 from the mask logits
# (the paper's value; the released code used 0), second-order smoothness 0.5/2^s, Adam 2e-4 (beta1 0.9),
# batch 4, sequence length 3. The weights 0.5 and 0.2 are the references' relative to that [-1, 1] term.
# Augmentation as in Zhou et al.: random scale in [1, 1.15], x and y drawn independently, and crop back only,
# one draw per batch; no colour jitter and no flip.
# Length: eigen_zhou has 39,810 training samples, 9,952 steps per epoch at batch 4; Zhou et al. trained for
# ~160-200k steps, so 21 epochs capped at max_steps 200,000 (= 20.1 epochs).
data:
  dataset: kitti_raw
  path: data/kitti_raw
  split: eigen_zhou
  height: 128
  width: 416
  frame_ids: [0, -1, 1]
  png: false
  color_jitter: false
  flip: false
  scale_crop: 0.15
  scale_crop_draw: batch
  gt_depth_source: lidar_x
  gt_rounding: monodepth2
model:
  depth: {name: dispnet, batch_norm: false}
  pose: {name: posexpnet, explainability: true}
  scales: [0, 1, 2, 3]
train:
  batch_size: 4
  epochs: 21
  max_steps: 200000
  lr: 2.0e-4
  betas: [0.9, 0.999]
  scheduler_step: 0
losses:
  - {name: view_synthesis_l1, weight: 1.0, use_explainability: true, pixel_scale: 2.0, out_of_view: mid_grey}
  - {name: explainability, weight: 0.2}
  - {name: second_order_smoothness, weight: 0.5}
output:
  dir: runs/zhou
eval:
  split: eigen
