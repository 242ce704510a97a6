# The embedded turntable set (rendered and cached on first use), the paper's protocol:
# train on videos 1 and 4 (30° and 60° elevation), test on video 2 (45°).
methods: [dhog, gsgb, mkr, mkl-f, mkl-m, mkl-learned]
device: auto
seed: 0
data:
  root: null
  cache_dir: data_cache
  train_videos: [1, 4]
  test_videos: [2]
  crop_size: 96
embedding:
  gb_dim: 100
  dhog_dim: 75
  pose_prior: true
  sigma_theta: 30.0
kernels:
  normalize: none
regression:
  alpha: 0.01
  heldout: cross-elevation
