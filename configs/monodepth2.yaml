# monodepth2 (Godard et al., ICCV 2019), monocular, 640x192, ResNet18, as nianticlabs/monodepth2 trains it.
# Differences from monodepth2's code, each with its reason and size in FIDELITY.md ("## monodepth2"): each
# drive's calibrated K instead of one fixed K; exact warp sampling, as monodepth2 on torch 0.4.1 where its
# numbers come from (on torch >= 1.3 monodepth2 samples half a pixel off at the borders); StepLR stepped after the epoch; seeded tie-break noise; the image pyramid resized from
# scale 0 with antialiased bilinear instead of PIL's Lanczos chain (only the smoothness edge weights read it).
# ImageNet initialisation of both encoders, as monodepth2's default (--weights_init pretrained): torchvision's
# resnet18-f37072fd.pth from its cache ($TORCH_HOME/hub/checkpoints), downloaded there on first use; a local
# file path works too, and null trains from scratch.
data:
  dataset: kitti_raw
  path: data/kitti_raw
  split: eigen_zhou
  height: 192
  width: 640
  frame_ids: [0, -1, 1]
  png: false
  color_jitter: true
  flip: true
  gt_depth_source: lidar_x
  gt_rounding: monodepth2
model:
  depth: {name: resnet_depth, num_layers: 18, pretrained: imagenet, min_depth: 0.1, max_depth: 100.0}
  pose: {name: resnet_pose, num_layers: 18, pretrained: imagenet}
  scales: [0, 1, 2, 3]
train:
  batch_size: 12
  epochs: 20
  lr: 1.0e-4
  scheduler_step: 15
  scheduler_gamma: 0.1
losses:
  - {name: monodepth2_photometric, weight: 1.0, ssim_weight: 0.85, automask: true, avg_reprojection: false}
  - {name: edge_aware_smoothness, weight: 1.0e-3}
output:
  dir: runs/monodepth2
eval:
  split: eigen
