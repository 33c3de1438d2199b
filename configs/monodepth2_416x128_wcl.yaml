# PLG-IN Table 1 row "monodepth2 + WCL", 416x128 (also Table 3's chosen setting): lambda_w = 0.5,
# grid (n_c, n_r) = (16, 4), eps 1e-3, 100 iterations back-propagated, finest depth scale.
base: monodepth2_416x128.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0]}
output:
  dir: runs/monodepth2_416x128_wcl
