# The embeddings without the pose-manifold prior on between-image affinities.
methods: [gsgb, dhog, mkl-f, mkl-learned]
embedding:
  pose_prior: false
