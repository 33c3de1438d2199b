# PLG-IN Table 3 (top), monodepth2 416x128 + WCL with lambda_w = 0.5 at grid (n_c, n_r) = (16, 4).
# The same run as configs/monodepth2_416x128_wcl.yaml (the paper's chosen setting), kept so each table row has a file.
# Sources: reduction mean (the paper defines L_wass for one pair; monodepth2's photometric term does not grow
# with the number of sources either).
# Poses: model.reverse_pose network, T_{f->0} estimated by the pose network from its own pass (the paper:
# "estimated from I_A and I_B, respectively"), not inverted from T_{0->f} (reverse_pose: invert).
base: ../monodepth2_416x128.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0], reduction: mean}
model:
  reverse_pose: network
output:
  dir: runs/ablation/wcl_lambda0.5
