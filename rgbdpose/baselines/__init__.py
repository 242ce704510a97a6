"""Baselines beside the paper's methods: CNN-RGBD (``cnn``), a small network trained from scratch."""

from .cnn import (  # noqa: F401 - the package's API is the CNN's
    RGBD_CHANNELS,
    CNNBaselineSettings,
    CNNSettings,
    PoseCNN,
    RGBDAugmentation,
    __all__,
    from_state,
    lr_sweep,
    predict_cnn,
    prepare_rgbd,
    to_state,
    train_cnn,
)
