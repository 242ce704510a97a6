# Every kernel weighting in one run: they share the cached features and embeddings.
methods: [gsgb, dhog, mkr, mkl-f, mkl-m, mkl-learned, mkl-avg, mkl-ca]
report:
  weight_sweep_points: 21
