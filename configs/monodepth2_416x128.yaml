# monodepth2 at the low resolution used by PLG-IN's Table 1 (416x128).
base: monodepth2.yaml
data:
  height: 128
  width: 416
output:
  dir: runs/monodepth2_416x128
