# monodepth2 + WCL at 416x128 with a converged Sinkhorn engine (not a row of the paper). The paper's
# lambda_w 0.5, grid (16, 4), eps 1e-3 and 100 iterations, but eps-scaling with symmetric updates (~1 % from the
# exact OT cost at 100 iterations, where the paper's fixed eps is 13-19 % below it) and the envelope gradient of
# the final plan, computed by the streamed "online" backend (no (B, n, n) tensor, fused with torch.compile).
# Sources: reduction mean (the paper defines L_wass for one pair; monodepth2's photometric term does not grow
# with the number of sources either).
# Poses: model.reverse_pose network, T_{f->0} estimated by the pose network from its own pass (the paper:
# "estimated from I_A and I_B, respectively"), not inverted from T_{0->f} (reverse_pose: invert).
base: monodepth2_416x128.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, backend: online, anneal: true, scales: [0],
     reduction: mean}
model:
  reverse_pose: network
output:
  dir: runs/monodepth2_416x128_wcl_converged
