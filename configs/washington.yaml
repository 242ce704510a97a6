# The real RGB-D Object dataset (Lai et al., ICRA 2011). Give its root on the command line:
#   python train.py --config configs/washington.yaml data.root=/path/to/rgbd-dataset
# Same protocol as the paper: train on videos 1 and 4, test on video 2, every 5th frame
# (the frames that carry pose.txt; frame_step counts annotated frames).
methods: [dhog, gsgb, mkr, mkl-f, mkl-m, mkl-learned]
device: auto
seed: 0
data:
  root: null
  require_root: true
  cache_dir: data_cache
  train_videos: [1, 4]
  test_videos: [2]
  frame_step: 1
  skip_bad: true
  # the frozen protocol's crop (configs/protocol/panel-v1.yaml, configs/default.yaml): the real
  # set's object crops span about the same 60-200 pixels as the rendered ones
  crop_size: 96
embedding:
  # the paper's 100 and 75 where a category is large enough; a category with fewer training
  # images (a subset of the data, data.frame_step > 1) gets the largest that fits, with a warning
  gb_dim: auto
  dhog_dim: auto
  solver: auto
  # exact kNN for the local graph; approx (faiss HNSW, pip install rgbdpose[fast]) scales close to linearly
  # for much larger categories (recall 0.996 on a protocol-sized one, docs/embedding.md)
  knn: exact
