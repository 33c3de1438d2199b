# PLG-IN Table 2 row "monodepth2 + WCL", 640x192: lambda_w = 0.5, grid (16, 4), eps 1e-3, 100 iterations.
base: monodepth2_odom.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0]}
output:
  dir: runs/monodepth2_odom_wcl
