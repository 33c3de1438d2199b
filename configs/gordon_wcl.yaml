# PLG-IN Table 1 row "Gordon et al. + WCL": the depth consistency loss replaced by WCL, lambda_w = 3.0
# (grid (16, 4), eps 1e-3, 100 iterations, finest depth scale).
# Sources: reduction sum, as Gordon et al.'s code sums every term over the pairs and directions (the paper
# keeps each baseline's training process).
# Poses: model.reverse_pose network, inherited from gordon.yaml (T_{f->0} from its own pose-network pass).
base: gordon.yaml
remove_losses: [depth_consistency]
add_losses:
  - {name: wcl, weight: 3.0, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, grad: unrolled, scales: [0], reduction: sum}
output:
  dir: runs/gordon_wcl
