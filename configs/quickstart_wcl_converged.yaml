# quickstart_wcl.yaml with the converged Sinkhorn engine: eps-scaling with symmetric updates and the
# envelope gradient of the final plan, streamed by the "online" backend. Same lambda_w, grid, eps, iterations,
# seed and steps, for the paper-engine vs converged-engine comparison.
# Sources: reduction mean (the paper defines L_wass for one pair; monodepth2's photometric term does not grow
# with the number of sources either).
# Poses: model.reverse_pose network, T_{f->0} estimated by the pose network from its own pass (the paper:
# "estimated from I_A and I_B, respectively"), not inverted from T_{0->f} (reverse_pose: invert).
base: quickstart.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, backend: online, anneal: true, reduction: mean}
model:
  reverse_pose: network
output:
  dir: runs/quickstart_wcl_converged
