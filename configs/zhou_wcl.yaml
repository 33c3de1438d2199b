# PLG-IN Table 1 row "Zhou et al. + WCL": zhou.yaml plus the Wasserstein consistency loss, lambda_w = 7.0,
# grid (n_c, n_r) = (16, 4), eps 1e-3, 100 Sinkhorn iterations back-propagated, on the finest depth scale.
base: zhou.yaml
add_losses:
  - {name: wcl, weight: 7.0, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0]}
output:
  dir: runs/zhou_wcl
