# Raw kernel values: the set kernel is not cosine-normalised before combining.
methods: [mkr, mkl-f, mkl-m, mkl-learned]
kernels:
  normalize: none
