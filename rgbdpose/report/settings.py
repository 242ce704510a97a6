"""Settings of the run report: figures, TensorBoard and the profiler trace.

The only definition of these fields: ``report:`` in the run configuration is built from this
class (:mod:`rgbdpose.settings`).
"""

from __future__ import annotations

from dataclasses import dataclass

from rgbdpose.settings import setting, validate

__all__ = ["ReportSettings"]


def _non_negative_int(v) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else "must be an integer >= 0"


@dataclass(frozen=True)
class ReportSettings:
    """What a run writes besides its metrics (docs/reports.md)."""

    #: Write the figures (figures/*.png) of the run.
    figures: bool = True
    #: Write TensorBoard event files (tb/).
    tensorboard: bool = True
    #: Test images per category in the pose-arrow figure.
    n_arrow_samples: int = setting(8, check=_non_negative_int)
    #: Points on the η_rgb grid of the kernel-weight sweep figure (0 = no sweep).
    weight_sweep_points: int = setting(11, check=_non_negative_int)
    #: The embedding projector of TensorBoard (one category's local features).
    projector: bool = True
    #: Record a torch.profiler trace of every group into tb/profile/ (docs/reports.md); the
    #: named stage ranges group its ops. Off by default: a trace holds every op.
    profile: bool = False

    def __post_init__(self) -> None:
        validate(self, "report")
