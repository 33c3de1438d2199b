# PLG-IN Table 1 row "Gordon et al. wo depth consis. loss" (double dagger): gordon.yaml without depth consistency.
base: gordon.yaml
remove_losses: [depth_consistency]
output:
  dir: runs/gordon_nodc
