# The default run: the embedded turntable set (rendered and cached on first use), the paper's
# protocol: train on videos 1 and 4 (30° and 60° elevation), test on video 2 (45°).
#
# Every value here is the code's default (the stages' settings dataclasses; a test checks that
# they agree): this file lists what a user usually edits. Every other key, its default and its
# allowed values: `python train.py --cfg job`, or the dataclasses (docs/usage.md).
methods: [dhog, gsgb, mkr, mkl-f, mkl-m, mkl-learned, mkl-select]
seed: 0
data:
  root: null             # the RGB-D Object dataset's rgbd-dataset/ folder; null: the embedded set
  cache_dir: data_cache  # rendered set, descriptors and embeddings, keyed by their settings
  train_videos: [1, 4]
  test_videos: [2]
