"""Settings of the CNN-RGBD baseline: how :func:`rgbdpose.baselines.cnn.training.train_cnn` trains
(:class:`CNNSettings`) and the run's ``cnn:`` section (:class:`CNNBaselineSettings`)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Optional, Tuple

from ...settings import positive, positive_int, positive_list, setting, unit_interval, validate

__all__ = ["CNNSettings", "CNNBaselineSettings"]


def _optional_positive(v) -> str | None:
    return None if v is None else positive(v)


@dataclass(frozen=True)
class CNNSettings:
    """How :func:`train_cnn` trains: the optimisation budget, the schedule and the augmentation.

    Attributes:
        steps: optimiser steps.
        batch_size: crops per step (at most the number of training crops).
        lr: the peak learning rate of Adam.
        weight_decay: L2 weight decay (torch's coupled form).
        width: first-block width of the network.
        warmup: fraction of the steps of linear LR warm-up, in [0, 1).
        seed: seed of everything random (initialisation, batch order, augmentation).
        augment: yaw-preserving augmentation on or off (:class:`RGBDAugmentation`).
        max_shift: the largest random shift of the augmentation, in pixels.

    Example:
        >>> CNNSettings(steps=10).replace(lr=3e-3).lr
        0.003
    """

    steps: int = setting(300, check=positive_int)
    batch_size: int = setting(32, check=positive_int)
    lr: float = setting(1e-3, check=positive)
    weight_decay: float = 1e-4
    width: int = setting(16, check=positive_int)
    warmup: float = setting(0.05, check=unit_interval)
    #: Set per category by the run (from its top-level seed), so not a config key.
    seed: int = setting(0, config=False)
    augment: bool = True
    max_shift: int = 4

    def __post_init__(self) -> None:
        validate(self, "cnn")

    def replace(self, **changes) -> "CNNSettings":
        """A copy with some fields changed (checked again)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class CNNBaselineSettings(CNNSettings):
    """The run's CNN-RGBD baseline (``cnn:`` in the config): :class:`CNNSettings`, where a null
    ``lr`` is chosen from ``lr_grid`` on a cross-elevation split of the training videos (never
    the test video), and the crops are resized to ``input_size``."""

    #: The peak learning rate of Adam; null = chosen from lr_grid on the training videos.
    lr: Optional[float] = setting(None, check=_optional_positive)
    #: The learning rates tried when lr is null (fit one training video, score the other).
    lr_grid: Tuple[float, ...] = setting((3e-3, 1e-3, 3e-4), check=positive_list)
    #: Side (px) of the square RGB-D planes the network sees.
    input_size: int = setting(64, check=positive_int)

    def training(self, seed: int) -> CNNSettings:
        """The training settings of one fit: these values, the given seed, and ``lr`` (or, when it
        is chosen, the grid's first value until the sweep replaces it)."""
        kw = {f.name: getattr(self, f.name) for f in fields(CNNSettings)}
        return CNNSettings(**{**kw, "seed": seed, "lr": self.lr if self.lr is not None else self.lr_grid[0]})
