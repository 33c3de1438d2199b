# monodepth2 + the Wasserstein consistency loss (PLG-IN), 640x192: lambda_w = 0.5, grid (n_c, n_r) = (16, 4),
# eps = 1e-3, 100 Sinkhorn iterations back-propagated (the paper's settings).
base: monodepth2.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled}
output:
  dir: runs/monodepth2_wcl
