# PLG-IN Table 1 row "vid2depth + WCL": the ICP loss replaced by WCL, lambda_w = 2.0 (grid (16, 4), eps 1e-3,
# 100 iterations, finest depth scale).
# Sources: reduction sum, as vid2depth's code sums its reconstruction and ICP terms over the frame pairs (the
# paper keeps each baseline's training process).
# Poses: model.reverse_pose network, T_{f->0} estimated by the pose network from its own pass (the paper:
# "estimated from I_A and I_B, respectively"), not inverted from T_{0->f} (reverse_pose: invert).
base: vid2depth.yaml
remove_losses: [icp]
add_losses:
  - {name: wcl, weight: 2.0, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0], reduction: sum}
model:
  reverse_pose: network
output:
  dir: runs/vid2depth_wcl
