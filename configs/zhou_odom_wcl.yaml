# PLG-IN Table 2 row "Zhou et al. + WCL": zhou_odom.yaml plus WCL, lambda_w = 7.0 as for depth (grid (16, 4),
# eps 1e-3, 100 iterations, finest depth scale), summed over the 4 sources of each 5-frame sample.
# Sources: reduction sum, as SfMLearner.py sums its view synthesis over the sources (the paper keeps each
# baseline's training process): lambda_w keeps its ratio to that term for 3- and 5-frame samples alike.
# Poses: model.reverse_pose network, T_{f->0} estimated by the pose network from its own pass (the paper:
# "estimated from I_A and I_B, respectively"), not inverted from T_{0->f} (reverse_pose: invert).
base: zhou_odom.yaml
add_losses:
  - {name: wcl, weight: 7.0, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0], reduction: sum}
model:
  reverse_pose: network
output:
  dir: runs/zhou_odom_wcl
