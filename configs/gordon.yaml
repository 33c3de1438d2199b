# Gordon et al. 2019 ("Depth from videos in the wild"), PLG-IN Table 1 row "Gordon et al.", 416x128
# (REFERENCE.md section 4): ResNet18 U-Net depth network with a single (full-resolution) output, separate
# ResNet18 pose network run once per direction (model.reverse_pose: network) so that the motion cycle
# consistency is informative; photometric L1 0.85 + SSIM 3.0 on half the SSIM dissimilarity, in both directions
# of each pair, masked by Gordon et al.'s occlusion-aware "closer" test; edge-aware smoothness 1e-2 on the
# mean-normalised disparity; depth consistency 1e-2; rotation / translation cycle consistency 1e-3 / 1e-2;
# Adam 2e-4, batch 4, gradient norm clipped at 10.
# Not reproduced: learned intrinsics (the dataset's calibration is used, as for the other rows) and the
# object-motion field with its smoothing (rigid ego-motion only). Augmentation: random scale-crop as Zhou et al.,
# no colour jitter, no flip (REFERENCE names none for this baseline). Length as zhou.yaml (~200k steps).
data:
  dataset: kitti_raw
  path: data/kitti_raw
  split: eigen_zhou
  height: 128
  width: 416
  frame_ids: [0, -1, 1]
  png: false
  # Augmentation as depth_from_video_in_the_wild (reader.py, model.py's DataReader call): random flip (p 0.5,
  # cx -> W - cx) and colour (brightness +-0.1, contrast and saturation 0.85-1.15, hue +-0.1, each with p 0.5,
  # on the images the losses read too: jitter_style gordon); no scale-crop (random_scale_crop=False).
  color_jitter: true
  jitter_style: gordon
  flip: true
  scale_crop: 0.0
  gt_depth_source: lidar_x
  gt_rounding: monodepth2
model:
  depth: {name: resnet_depth, num_layers: 18, pretrained: null, min_depth: 0.1, max_depth: 100.0}
  pose: {name: resnet_pose, num_layers: 18, pretrained: null}
  scales: [0]
  reverse_pose: network
train:
  batch_size: 4
  epochs: 21
  max_steps: 200000
  lr: 2.0e-4
  betas: [0.9, 0.999]
  scheduler_step: 0
  grad_clip: 10.0
losses:
  - {name: gordon_photometric, weight: 1.0, l1_weight: 0.85, ssim_weight: 3.0, occlusion_aware: true,
     both_directions: true, scales: [0]}
  - {name: edge_aware_smoothness, weight: 1.0e-2, mean_normalize: true, scale_decay: false, scales: [0]}
  - {name: depth_consistency, weight: 1.0e-2}
  - {name: pose_cycle_consistency, weight: 1.0, rotation_weight: 1.0e-3, translation_weight: 1.0e-2}
output:
  dir: runs/gordon
eval:
  split: eigen
