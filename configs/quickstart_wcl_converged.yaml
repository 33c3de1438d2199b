# quickstart_wcl.yaml with the converged Sinkhorn engine (issue 7): eps-scaling with symmetric updates and the
# envelope gradient of the final plan, streamed by the "online" backend. Same lambda_w, grid, eps, iterations,
# seed and steps, for the paper-engine vs converged-engine comparison.
base: quickstart.yaml
add_losses:
  - {name: wcl, weight: 0.5, n_c: 16, n_r: 4, eps: 1.0e-3, n_iters: 100, backend: online, anneal: true}
output:
  dir: runs/quickstart_wcl_converged
