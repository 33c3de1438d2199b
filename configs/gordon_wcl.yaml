# PLG-IN Table 1 row "Gordon et al. + WCL": the depth consistency loss replaced by WCL, lambda_w = 3.0
# (grid (16, 4), eps 1e-3, 100 iterations, finest depth scale).
base: gordon.yaml
remove_losses: [depth_consistency]
add_losses:
  - {name: wcl, weight: 3.0, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0]}
output:
  dir: runs/gordon_wcl
