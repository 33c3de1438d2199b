# Zhou et al. without the explainability mask (their released setting, lambda_e = 0): PoseExpNet without its
# mask branch, plain L1 view synthesis, no regulariser.
base: zhou.yaml
model:
  pose: {name: posexpnet, explainability: false}
remove_losses: [view_synthesis_l1, explainability]
add_losses:
  - {name: view_synthesis_l1, weight: 1.0, use_explainability: false, out_of_view: mid_grey}
output:
  dir: runs/zhou_noexp
