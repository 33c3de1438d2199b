# PLG-IN Table 3 (bottom), monodepth2 416x128 + WCL with grid (n_c, n_r) = (16, 8) at lambda_w = 0.5.
base: ../monodepth2_416x128.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 8, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0]}
output:
  dir: runs/ablation/wcl_nc16_nr8
