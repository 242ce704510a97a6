"""Settings of the kernel stage (``kernels:`` in the run config); the stage is :mod:`rgbdpose.kernels.stage`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Tuple

from rgbdpose.settings import positive, positive_int, positive_list, setting, to_dict, validate

__all__ = ["KernelSettings"]


def _scales(v) -> str | None:
    """The scale grid may be empty (fixed scales only), else positive numbers."""
    return None if len(v) == 0 else positive_list(v)


@dataclass(frozen=True)
class KernelSettings:
    """Settings of the kernel stage (see the module docstring); ``kernels:`` in the run config."""

    #: cosine: K_ij / sqrt(K_ii K_jj) before combining; none: raw values; trace: K / mean diag;
    #: center: cosine, then centring in feature space (both kernels).
    normalize: Literal["cosine", "none", "trace", "center"] = "none"
    #: Bandwidths are the median heuristic times these factors (the fixed values; with
    #: regression.tuning=grid each method chooses among scale_grid on held-out training data).
    rgb_bandwidth_scale: float = setting(1.0, check=positive)
    #: The depth kernel G's bandwidth as a multiple of its median heuristic.
    depth_bandwidth_scale: float = setting(1.0, check=positive)
    #: Scales at which both kernels are computed for selection (the fixed scales are added).
    scale_grid: Tuple[float, ...] = setting((0.25, 0.5, 1.0, 2.0, 4.0), check=_scales)
    #: in-sample: training rows from the eigenmap itself; out-of-sample: every training image
    #: embedded like a test image, itself left out (an ablation, docs/fusion.md);
    #: depth-out-of-sample: so for the depth kernel's rows only, the visual rows in sample.
    train_rows: Literal["in-sample", "out-of-sample", "depth-out-of-sample"] = "in-sample"
    #: G on the dHOG embedding (the paper) or on the raw dHOG descriptor.
    depth_features: Literal["embedding", "raw"] = "embedding"
    #: The visual kernel: rff (inner products of random Fourier mean maps, O(n K d D + n^2 D), an
    #: unbiased estimate of the mean-map kernel at the fixed bandwidth; the default since
    #: 2026-12-24, a fifth of exact's time) or exact (the mean-map set kernel, O(n^2 K^2 d), whose
    #: bandwidth is also selected on scale_grid; see docs/embedding.md).
    set_kernel: Literal["exact", "rff"] = "rff"
    #: Orthogonal random frequencies of the rff kernel (2x as many features).
    rff_frequencies: int = setting(1024, check=positive_int)
    #: Seeds the random frequencies; the run's top-level ``seed``.
    seed: int = setting(0, config=False)

    def __post_init__(self):
        object.__setattr__(self, "scale_grid", tuple(float(s) for s in self.scale_grid))
        validate(self, "kernels")

    def nodes(self, which: str) -> tuple[float, ...]:
        """Sorted scales at which the ``"rgb"`` or ``"depth"`` kernel is computed."""
        fixed = self.rgb_bandwidth_scale if which == "rgb" else self.depth_bandwidth_scale
        if which == "rgb" and self.set_kernel == "rff":
            return (float(fixed),)  # rff frequencies are drawn for one bandwidth
        return tuple(sorted(set(self.scale_grid) | {float(fixed)}))

    def to_dict(self) -> dict:
        return to_dict(self)
