# PLG-IN Table 1 row "vid2depth + WCL": the ICP loss replaced by WCL, lambda_w = 2.0 (grid (16, 4), eps 1e-3,
# 100 iterations, finest depth scale).
base: vid2depth.yaml
remove_losses: [icp]
add_losses:
  - {name: wcl, weight: 2.0, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0]}
output:
  dir: runs/vid2depth_wcl
