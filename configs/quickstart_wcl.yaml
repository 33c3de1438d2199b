# The quickstart (monodepth2 from scratch on synthetic data, 192x64, 600 steps) + the Wasserstein consistency
# loss with the paper's settings: lambda_w = 0.5, grid (16, 4), eps = 1e-3, 100 Sinkhorn iterations
# back-propagated (unrolled). Same seed and steps as quickstart.yaml, for the with/without comparison.
# Sources: reduction mean (the paper defines L_wass for one pair; monodepth2's photometric term does not grow
# with the number of sources either).
# Poses: model.reverse_pose network, T_{f->0} estimated by the pose network from its own pass (the paper:
# "estimated from I_A and I_B, respectively"), not inverted from T_{0->f} (reverse_pose: invert).
base: quickstart.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, reduction: mean}
model:
  reverse_pose: network
output:
  dir: runs/quickstart_wcl
