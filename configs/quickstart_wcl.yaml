# The quickstart (monodepth2 from scratch on synthetic data, 320x96, 300 steps) + the Wasserstein consistency
# loss with the paper's settings: lambda_w = 0.5, grid (16, 4), eps = 1e-3, 100 Sinkhorn iterations
# back-propagated (unrolled). Same seed and steps as quickstart.yaml, for the with/without comparison.
base: quickstart.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled}
output:
  dir: runs/quickstart_wcl
