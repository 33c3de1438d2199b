# Gordon et al. 2019 ("Depth from videos in the wild"), PLG-IN Table 1 row "Gordon et al.", 416x128
# (FIDELITY.md "Gordon et al. 2019", reference google-research depth_from_video_in_the_wild): ResNet18 U-Net
# depth network with a single (full-resolution) output and randomised layer normalisation in its encoder; a
# separate ResNet18 pose network run once per direction (model.reverse_pose: network) that also learns the
# camera intrinsics (softplus focal lengths x [W, H], principal point offset, mean over its passes; the losses
# use them instead of the calibration); photometric L1 0.85 on closer-masked pixels + SSIM 3.0 on half the
# depth-proximity-weighted SSIM dissimilarity (c1 = inf, c2 = 9e-6), in both directions of each pair;
# edge-aware smoothness 1e-2 of the mean-normalised inverse depth of every frame; depth consistency 1e-2;
# rotation / translation cycle consistency 1e-3 / 1e-2 (normalised by the motions' size, translation weighted
# by the closer fraction); Adam 2e-4, batch 4, each parameter's gradient norm clipped at 10 (slim's per-variable
# rule: grad_clip_mode per_parameter); 1e6 steps (train.py's train_steps).
# Not reproduced: the object-motion field with its smoothing (rigid ego-motion only), Gordon et al.'s own
# depth decoder (softplus depth) and motion network (monodepth2's ResNet networks instead).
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
  depth: {name: resnet_depth, num_layers: 18, pretrained: null, min_depth: 0.1, max_depth: 100.0,
          norm: randomized_layer}
  pose: {name: resnet_pose, num_layers: 18, pretrained: null, learn_intrinsics: true}
  scales: [0]
  reverse_pose: network
train:
  batch_size: 4
  # train.py: train_steps 1e6; 101 epochs of eigen_zhou's 39,810 samples (9,952 steps each) cover them.
  epochs: 101
  max_steps: 1000000
  lr: 2.0e-4
  betas: [0.9, 0.999]
  scheduler_step: 0
  grad_clip: 10.0
  grad_clip_mode: per_parameter
losses:
  - {name: gordon_photometric, weight: 1.0, l1_weight: 0.85, ssim_weight: 3.0, both_directions: true, scales: [0]}
  - {name: gordon_smoothness, weight: 1.0e-2}
  - {name: depth_consistency, weight: 1.0e-2}
  - {name: pose_cycle_consistency, weight: 1.0, rotation_weight: 1.0e-3, translation_weight: 1.0e-2,
     occlusion_mask: true}
output:
  dir: runs/gordon
eval:
  split: eigen
