# vid2depth (Mahjourian et al. 2018), PLG-IN Table 1 row "vid2depth", 416x128 (every difference from
# research/vid2depth is listed in FIDELITY.md, section vid2depth):
# DispNet with batch norm, PoseExpNet with slim's batch norm (nets.py use_bn) and without a mask branch
# (vid2depth has no explainability mask),
# reconstruction loss L1 0.85 + valid-window SSIM 0.15 masked by the warp's validity, on both directions of
# every neighbour pair (all_pairs) at 4 scales, edge-aware first-order smoothness on the raw (not
# mean-normalised) disparity of every frame 0.05 / 2^s (all_frames), ICP loss 0.1 on every ordered neighbour
# pair at every pixel of every scale (vid2depth's density), Adam 2e-4, batch 4, sequence length 3.
# Smoothness: vid2depth sums 0.05 / 2^s * smooth_s over the 4 scales; edge_aware_smoothness averages its
# weight / 2^s * smooth_s over the scales, so weight 0.2 = 4 x 0.05 gives the same sum.
# Augmentation as vid2depth's reader.py: colour (gamma 0.8-1.2, brightness 0.5-2.0, per-channel 0.8-1.2,
# always, on the images the losses read too: jitter_style vid2depth) and the random scale 1-1.15 (x and y
# drawn independently) and crop back, one draw per sample (the reader's, before batching); no flip. Length as
# zhou.yaml (~200k steps).
data:
  dataset: kitti_raw
  path: data/kitti_raw
  split: eigen_zhou
  height: 128
  width: 416
  frame_ids: [0, -1, 1]
  png: false
  color_jitter: true
  jitter_style: vid2depth
  flip: false
  scale_crop: 0.15
  scale_crop_draw: sample
  gt_depth_source: lidar_x
  gt_rounding: monodepth2
model:
  depth: {name: dispnet, batch_norm: true}
  pose: {name: posexpnet, explainability: false, batch_norm: true}
  scales: [0, 1, 2, 3]
train:
  batch_size: 4
  epochs: 21
  max_steps: 200000
  lr: 2.0e-4
  betas: [0.9, 0.999]
  scheduler_step: 0
losses:
  - {name: vid2depth_photometric, weight: 1.0, l1_weight: 0.85, ssim_weight: 0.15, all_pairs: true}
  - {name: edge_aware_smoothness, weight: 0.2, mean_normalize: false, scale_decay: true, all_frames: true}
  - {name: icp, weight: 0.1, n_c: 1, n_r: 1}
output:
  dir: runs/vid2depth
eval:
  split: eigen
