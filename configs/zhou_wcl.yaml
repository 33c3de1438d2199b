# PLG-IN Table 1 row "Zhou et al. + WCL": zhou.yaml plus the Wasserstein consistency loss, lambda_w = 7.0,
# grid (n_c, n_r) = (16, 4), eps 1e-3, 100 Sinkhorn iterations back-propagated, on the finest depth scale.
# Sources: reduction sum, as SfMLearner.py sums its view synthesis over the sources (the paper keeps each
# baseline's training process): lambda_w keeps its ratio to that term for 3- and 5-frame samples alike.
# Poses: model.reverse_pose network, T_{f->0} estimated by the pose network from its own pass (the paper:
# "estimated from I_A and I_B, respectively"), not inverted from T_{0->f} (reverse_pose: invert).
base: zhou.yaml
add_losses:
  - {name: wcl, weight: 7.0, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0], reduction: sum}
model:
  reverse_pose: network
output:
  dir: runs/zhou_wcl
