# vid2depth (Mahjourian et al. 2018), PLG-IN Table 1 row "vid2depth", 416x128 (REFERENCE.md section 3):
# DispNet with batch norm, PoseExpNet without a mask branch (vid2depth has no explainability mask),
# 4-scale reconstruction loss L1 0.85 + valid-window SSIM 0.15 masked by the warp's validity,
# edge-aware first-order smoothness on the raw (not mean-normalised) disparity 0.05 / 2^s, ICP loss 0.1,
# Adam 2e-4, batch 4, sequence length 3.
# Smoothness: vid2depth sums 0.05 / 2^s * smooth_s over the 4 scales; edge_aware_smoothness averages its
# weight / 2^s * smooth_s over the scales, so weight 0.2 = 4 x 0.05 gives the same sum.
# Augmentation: random scale-crop as Zhou et al. (vid2depth's data pipeline derives from SfMLearner's; REFERENCE
# names no other augmentation), no colour jitter, no flip. Length as zhou.yaml (~200k steps).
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
  gt_depth_source: lidar_x
  gt_rounding: monodepth2
model:
  depth: {name: dispnet, batch_norm: true}
  pose: {name: posexpnet, explainability: false}
  scales: [0, 1, 2, 3]
train:
  batch_size: 4
  epochs: 21
  max_steps: 200000
  lr: 2.0e-4
  betas: [0.9, 0.999]
  scheduler_step: 0
losses:
  - {name: vid2depth_photometric, weight: 1.0, l1_weight: 0.85, ssim_weight: 0.15}
  - {name: edge_aware_smoothness, weight: 0.2, mean_normalize: false, scale_decay: true}
  - {name: icp, weight: 0.1}
output:
  dir: runs/vid2depth
eval:
  split: eigen
