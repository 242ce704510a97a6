"""CNN-RGBD: a small convolutional pose regressor trained from scratch.

A modern stand-in baseline for the kernel methods: a plain-torch conv net that maps an
RGB-D crop to the unit-circle target ``V = (cos θ, sin θ)`` (conventions in
docs/architecture.md). No pretrained weights are used; every weight is learned from the
training videos of the split. See docs/baselines.md.

Modules:

- :mod:`.inputs`: :func:`prepare_rgbd`, the crops as fixed-size planes (``RGBD_CHANNELS``)::

      0, 1, 2  R, G, B in [0, 1]
      3        depth, (d − median object depth) / depth_scale, clipped, 0 at holes
      4        hole plane: 1 where depth is missing, else 0
      5        object mask plane (only with ``with_mask=True``, the default)

- :mod:`.augment`: :class:`RGBDAugmentation`, yaw-preserving ``kornia.augmentation`` ops.
- :mod:`.network`: :class:`PoseCNN`, :func:`predict_cnn` and the checkpoints
  (:func:`to_state`, :func:`from_state`).
- :mod:`.settings`: :class:`CNNSettings` (and the run's :class:`CNNBaselineSettings`); :mod:`.training`:
  :func:`train_cnn` and :func:`lr_sweep`.
"""

from .augment import RGBDAugmentation
from .inputs import RGBD_CHANNELS, prepare_rgbd
from .network import PoseCNN, from_state, predict_cnn, to_state
from .settings import CNNBaselineSettings, CNNSettings
from .training import lr_sweep, train_cnn

__all__ = [
    "RGBD_CHANNELS",
    "RGBDAugmentation",
    "prepare_rgbd",
    "PoseCNN",
    "CNNSettings",
    "CNNBaselineSettings",
    "train_cnn",
    "predict_cnn",
    "lr_sweep",
    "to_state",
    "from_state",
]
