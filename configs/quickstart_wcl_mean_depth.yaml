# quickstart_wcl.yaml with the scale-aware WCL (beyond the paper, not a paper row): both clouds of each
# pair divided by the pair's joint mean depth inside the autograd graph, so the loss no longer rewards a smaller
# scene, and eps relative to the squared mean depth: 1e-4, sqrt(eps) = 1 % of the mean depth. Same lambda_w 0.5
# (not tuned for the dimensionless loss), grid, iterations, engine, seed and steps as quickstart_wcl.yaml.
# Sources: reduction mean (the paper defines L_wass for one pair; monodepth2's photometric term does not grow
# with the number of sources either).
# Poses: model.reverse_pose network, T_{f->0} estimated by the pose network from its own pass (the paper:
# "estimated from I_A and I_B, respectively"), not inverted from T_{0->f} (reverse_pose: invert).
base: quickstart.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-4, n_iters: 100, grad: unrolled, reduction: mean,
     normalize: mean_depth}
model:
  reverse_pose: network
output:
  dir: runs/quickstart_wcl_mean_depth
