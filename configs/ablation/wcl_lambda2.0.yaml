# PLG-IN Table 3 (top), monodepth2 416x128 + WCL with lambda_w = 2.0 at grid (n_c, n_r) = (16, 4).
base: ../monodepth2_416x128.yaml
add_losses:
  - {name: wcl, weight: 2.0, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0]}
output:
  dir: runs/ablation/wcl_lambda2.0
