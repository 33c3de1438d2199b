# PLG-IN Table 3 (bottom), monodepth2 416x128 + WCL with grid (n_c, n_r) = (32, 4) at lambda_w = 0.5.
base: ../monodepth2_416x128.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 32, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0]}
output:
  dir: runs/ablation/wcl_nc32_nr4
