# Published numbers of PLG-IN (Hirose et al. 2020), transcribed from the paper's Tables 1, 2 and 3.
#
# Each row of a table that this project can train is keyed by its config name: the path under configs/
# without ".yaml" (e.g. monodepth2_416x128_wcl, ablation/wcl_lambda0.1). Rows of other works that have no
# config here are listed under "other_methods". Bold marks of the paper are dropped; values are exactly as
# printed (Casser et al. are printed with four decimals).
#
# Depth metrics (Tables 1 and 3): KITTI Eigen test split (697 frames), depth capped at 80 m, per-image median
# scaling; abs_rel, sq_rel, rmse, rmse_log (lower is better), a1, a2, a3 = delta < 1.25, 1.25^2, 1.25^3 (higher
# is better). Pose (Table 2): ATE in metres, mean and std over the overlapping 5-frame snippets of KITTI
# odometry sequences 09 and 10.
#
# Row fields: method (the paper's label), resolution (WxH), wcl (whether the Wasserstein consistency loss is
# plugged in), baseline (for WCL rows: the row whose config the WCL row extends; vid2depth and Gordon et al.
# replace their own geometric loss, so their baseline is the row without it), note (the paper's footnote).

metric_names: [abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3]

table1:
  caption: "Depth, KITTI Eigen split, self-supervised monocular, depth < 80 m"
  rows:
    zhou:
      method: Zhou et al.
      resolution: 416x128
      wcl: false
      metrics: {abs_rel: 0.208, sq_rel: 1.768, rmse: 6.856, rmse_log: 0.283, a1: 0.678, a2: 0.885, a3: 0.957}
    zhou_wcl:
      method: Zhou et al. + WCL
      resolution: 416x128
      wcl: true
      baseline: zhou
      metrics: {abs_rel: 0.171, sq_rel: 1.316, rmse: 6.080, rmse_log: 0.255, a1: 0.755, a2: 0.915, a3: 0.966}
    vid2depth:
      method: vid2depth
      resolution: 416x128
      wcl: false
      metrics: {abs_rel: 0.163, sq_rel: 1.240, rmse: 6.220, rmse_log: 0.250, a1: 0.762, a2: 0.916, a3: 0.968}
    vid2depth_noicp:
      method: vid2depth wo ICP loss
      resolution: 416x128
      wcl: false
      note: ICP loss removed from the original cost function
      metrics: {abs_rel: 0.175, sq_rel: 1.617, rmse: 6.267, rmse_log: 0.252, a1: 0.759, a2: 0.917, a3: 0.967}
    vid2depth_wcl:
      method: vid2depth + WCL
      resolution: 416x128
      wcl: true
      baseline: vid2depth_noicp
      metrics: {abs_rel: 0.165, sq_rel: 1.226, rmse: 5.892, rmse_log: 0.246, a1: 0.767, a2: 0.918, a3: 0.968}
    gordon:
      method: Gordon et al.
      resolution: 416x128
      wcl: false
      metrics: {abs_rel: 0.128, sq_rel: 0.959, rmse: 5.23, rmse_log: 0.212, a1: 0.845, a2: 0.947, a3: 0.976}
    gordon_nodc:
      method: Gordon et al. wo depth consis. loss
      resolution: 416x128
      wcl: false
      note: depth consistency loss removed from the original cost function; evaluated by the PLG-IN authors
      metrics: {abs_rel: 0.129, sq_rel: 0.945, rmse: 5.211, rmse_log: 0.214, a1: 0.839, a2: 0.944, a3: 0.976}
    gordon_wcl:
      method: Gordon et al. + WCL
      resolution: 416x128
      wcl: true
      baseline: gordon_nodc
      metrics: {abs_rel: 0.125, sq_rel: 0.915, rmse: 5.231, rmse_log: 0.210, a1: 0.844, a2: 0.947, a3: 0.977}
    monodepth2_416x128:
      method: monodepth2
      resolution: 416x128
      wcl: false
      metrics: {abs_rel: 0.128, sq_rel: 1.087, rmse: 5.171, rmse_log: 0.204, a1: 0.855, a2: 0.953, a3: 0.978}
    monodepth2_416x128_wcl:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      metrics: {abs_rel: 0.123, sq_rel: 0.920, rmse: 4.990, rmse_log: 0.201, a1: 0.858, a2: 0.953, a3: 0.980}
    monodepth2:
      method: monodepth2
      resolution: 640x192
      wcl: false
      metrics: {abs_rel: 0.115, sq_rel: 0.903, rmse: 4.863, rmse_log: 0.193, a1: 0.877, a2: 0.959, a3: 0.981}
    monodepth2_wcl:
      method: monodepth2 + WCL
      resolution: 640x192
      wcl: true
      baseline: monodepth2
      metrics: {abs_rel: 0.114, sq_rel: 0.813, rmse: 4.705, rmse_log: 0.191, a1: 0.874, a2: 0.959, a3: 0.981}
  other_methods:
    - method: Yang et al. (2017)
      resolution: 416x128
      metrics: {abs_rel: 0.182, sq_rel: 1.481, rmse: 6.501, rmse_log: 0.267, a1: 0.725, a2: 0.906, a3: 0.963}
    - method: LEGO
      resolution: 416x128
      metrics: {abs_rel: 0.162, sq_rel: 1.352, rmse: 6.276, rmse_log: 0.252, a1: 0.783, a2: 0.921, a3: 0.969}
    - method: GeoNet
      resolution: 416x128
      metrics: {abs_rel: 0.155, sq_rel: 1.296, rmse: 5.857, rmse_log: 0.233, a1: 0.793, a2: 0.931, a3: 0.973}
    - method: Fei et al.
      resolution: 416x128
      metrics: {abs_rel: 0.142, sq_rel: 1.124, rmse: 5.611, rmse_log: 0.223, a1: 0.813, a2: 0.938, a3: 0.975}
    - method: DDVO
      resolution: 416x128
      metrics: {abs_rel: 0.151, sq_rel: 1.257, rmse: 5.583, rmse_log: 0.228, a1: 0.810, a2: 0.936, a3: 0.974}
    - method: Yang et al. (2018)
      resolution: 416x128
      metrics: {abs_rel: 0.131, sq_rel: 1.254, rmse: 6.117, rmse_log: 0.220, a1: 0.826, a2: 0.931, a3: 0.973}
    - method: Casser et al.
      resolution: 416x128
      metrics: {abs_rel: 0.141, sq_rel: 1.026, rmse: 5.291, rmse_log: 0.2153, a1: 0.8160, a2: 0.9452, a3: 0.9791}
    - method: Luo et al.
      resolution: 384x112
      note: uses the ground-truth pose
      metrics: {abs_rel: 0.130, sq_rel: 2.086, rmse: 4.876, rmse_log: 0.205, a1: 0.878, a2: 0.946, a3: 0.970}

table2:
  caption: "Pose, KITTI odometry sequences 09 and 10, ATE (m) over 5-frame snippets, mean and std"
  rows:
    zhou_odom:
      method: Zhou et al.
      resolution: 416x128
      wcl: false
      frames: 5
      ate: {"09": {mean: 0.021, std: 0.017}, "10": {mean: 0.020, std: 0.015}}
    zhou_odom_wcl:
      method: Zhou et al. + WCL
      resolution: 416x128
      wcl: true
      baseline: zhou_odom
      frames: 5
      ate: {"09": {mean: 0.016, std: 0.011}, "10": {mean: 0.013, std: 0.009}}
    monodepth2_odom_416x128:
      method: monodepth2
      resolution: 416x128
      wcl: false
      frames: 2
      ate: {"09": {mean: 0.017, std: 0.009}, "10": {mean: 0.015, std: 0.010}}
    monodepth2_odom_416x128_wcl:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_odom_416x128
      frames: 2
      ate: {"09": {mean: 0.016, std: 0.009}, "10": {mean: 0.014, std: 0.010}}
    monodepth2_odom:
      method: monodepth2
      resolution: 640x192
      wcl: false
      frames: 2
      ate: {"09": {mean: 0.017, std: 0.008}, "10": {mean: 0.015, std: 0.010}}
    monodepth2_odom_wcl:
      method: monodepth2 + WCL
      resolution: 640x192
      wcl: true
      baseline: monodepth2_odom
      frames: 2
      ate: {"09": {mean: 0.016, std: 0.008}, "10": {mean: 0.014, std: 0.010}}
  other_methods:
    - method: ORB-SLAM (full)
      resolution: full size
      ate: {"09": {mean: 0.014, std: 0.008}, "10": {mean: 0.012, std: 0.011}}
    - method: ORB-SLAM (short)
      resolution: full size
      ate: {"09": {mean: 0.064, std: 0.141}, "10": {mean: 0.064, std: 0.130}}

table3:
  caption: "Ablation of monodepth2 + WCL at 416x128: lambda_w (top, n_c = 16, n_r = 4) and grid (bottom, lambda_w = 0.5)"
  rows:
    monodepth2_416x128:
      method: monodepth2
      resolution: 416x128
      wcl: false
      lambda: null
      n_c: null
      n_r: null
      metrics: {abs_rel: 0.128, sq_rel: 1.087, rmse: 5.171, rmse_log: 0.204, a1: 0.855, a2: 0.953, a3: 0.978}
    ablation/wcl_lambda0.1:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.1
      n_c: 16
      n_r: 4
      metrics: {abs_rel: 0.127, sq_rel: 0.995, rmse: 5.039, rmse_log: 0.204, a1: 0.853, a2: 0.954, a3: 0.979}
    ablation/wcl_lambda0.3:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.3
      n_c: 16
      n_r: 4
      metrics: {abs_rel: 0.125, sq_rel: 0.965, rmse: 5.019, rmse_log: 0.202, a1: 0.856, a2: 0.953, a3: 0.979}
    ablation/wcl_lambda0.5:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.5
      n_c: 16
      n_r: 4
      metrics: {abs_rel: 0.123, sq_rel: 0.920, rmse: 4.990, rmse_log: 0.201, a1: 0.858, a2: 0.953, a3: 0.980}
    ablation/wcl_lambda0.7:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.7
      n_c: 16
      n_r: 4
      metrics: {abs_rel: 0.124, sq_rel: 0.922, rmse: 5.023, rmse_log: 0.201, a1: 0.853, a2: 0.954, a3: 0.980}
    ablation/wcl_lambda1.0:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 1.0
      n_c: 16
      n_r: 4
      metrics: {abs_rel: 0.128, sq_rel: 0.993, rmse: 5.158, rmse_log: 0.205, a1: 0.847, a2: 0.950, a3: 0.979}
    ablation/wcl_lambda2.0:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 2.0
      n_c: 16
      n_r: 4
      metrics: {abs_rel: 0.132, sq_rel: 1.045, rmse: 5.201, rmse_log: 0.207, a1: 0.845, a2: 0.949, a3: 0.978}
    ablation/wcl_nc64_nr16:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.5
      n_c: 64
      n_r: 16
      metrics: {abs_rel: 0.127, sq_rel: 0.961, rmse: 5.143, rmse_log: 0.204, a1: 0.849, a2: 0.952, a3: 0.979}
    ablation/wcl_nc32_nr16:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.5
      n_c: 32
      n_r: 16
      metrics: {abs_rel: 0.127, sq_rel: 0.976, rmse: 5.052, rmse_log: 0.203, a1: 0.852, a2: 0.953, a3: 0.979}
    ablation/wcl_nc64_nr8:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.5
      n_c: 64
      n_r: 8
      metrics: {abs_rel: 0.126, sq_rel: 0.957, rmse: 5.081, rmse_log: 0.203, a1: 0.853, a2: 0.953, a3: 0.979}
    ablation/wcl_nc32_nr8:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.5
      n_c: 32
      n_r: 8
      metrics: {abs_rel: 0.126, sq_rel: 0.933, rmse: 5.039, rmse_log: 0.203, a1: 0.853, a2: 0.952, a3: 0.979}
    ablation/wcl_nc16_nr8:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.5
      n_c: 16
      n_r: 8
      metrics: {abs_rel: 0.125, sq_rel: 0.933, rmse: 5.039, rmse_log: 0.203, a1: 0.853, a2: 0.952, a3: 0.979}
    ablation/wcl_nc32_nr4:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.5
      n_c: 32
      n_r: 4
      metrics: {abs_rel: 0.125, sq_rel: 0.938, rmse: 5.006, rmse_log: 0.202, a1: 0.854, a2: 0.953, a3: 0.980}
    ablation/wcl_nc16_nr4:
      method: monodepth2 + WCL
      resolution: 416x128
      wcl: true
      baseline: monodepth2_416x128
      lambda: 0.5
      n_c: 16
      n_r: 4
      metrics: {abs_rel: 0.123, sq_rel: 0.920, rmse: 4.990, rmse_log: 0.201, a1: 0.858, a2: 0.953, a3: 0.980}
