# MKL-M and learned weights with the i.i.d. closed-form leave-one-out objective
# (the default is cross-elevation; see docs/method.md §6 and docs/fusion.md §5).
methods: [mkl-m, mkl-learned]
regression:
  heldout: loo
