# One model per instance (100 training images each), its hyperparameters and weights chosen by
# leave-one-out: with one instance the cross-elevation split (fit on 30°, score 60°) chooses
# worse than leave-one-out, and fused methods lost to gsGB with it (docs/fusion.md §5).
data:
  model_level: instance
regression:
  heldout: loo
