# PLG-IN Table 2 row "Zhou et al. + WCL": zhou_odom.yaml plus WCL, lambda_w = 7.0 as for depth (grid (16, 4),
# eps 1e-3, 100 iterations, finest depth scale), summed over the 4 sources of each 5-frame sample.
base: zhou_odom.yaml
add_losses:
  - {name: wcl, weight: 7.0, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0]}
output:
  dir: runs/zhou_odom_wcl
