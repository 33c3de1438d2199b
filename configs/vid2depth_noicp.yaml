# PLG-IN Table 1 row "vid2depth wo ICP loss" (dagger): vid2depth.yaml without the ICP loss.
base: vid2depth.yaml
remove_losses: [icp]
output:
  dir: runs/vid2depth_noicp
