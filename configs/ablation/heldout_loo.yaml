# MKL-M and learned weights with the i.i.d. closed-form leave-one-out objective
# (the default is cross-elevation; see METHOD.md §6).
methods: [mkl-m, mkl-learned]
regression:
  heldout: loo
