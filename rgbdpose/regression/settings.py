"""Settings of the regression stage: how each method's λ, bandwidth scales and weights are chosen.

The only definition of these fields: ``regression:`` in the run configuration is built from
this class (:mod:`rgbdpose.settings`), and :class:`rgbdpose.regression.pose.PoseRegressor` takes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Literal, Optional, Tuple

import numpy as np

from rgbdpose.settings import choices, optional_positive_int, positive, positive_int, positive_list, setting, to_dict, validate

__all__ = ["DEFAULT_ALPHA_GRID", "GuardSettings", "LearnedSettings", "RegressionSettings", "HELDOUT_SCHEMES"]

#: λ relative to the mean diagonal of the regularised kernel: 1e-4 ... 10, 3 values a decade.
DEFAULT_ALPHA_GRID = tuple(float(x) for x in np.logspace(-4, 1, 16))


def _finite(v) -> str | None:
    return None if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) else "must be a finite number"


def _unit_closed(v) -> str | None:
    return None if isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 1 else "must be in [0, 1]"


def _open_unit(v) -> str | None:
    return None if isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < 1 else "must be in (0, 1)"


def _non_negative(v) -> str | None:
    return None if isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 else "must be >= 0"


def _steps(v) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 0 else "must be an integer >= 0"


def _sectors(v) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and (v == 0 or v >= 2) else \
        "must be 0 (no monitor split) or an integer >= 2"


@dataclass(frozen=True)
class GuardSettings:
    """The optimiser of a learned kernel and its guard against fitting the objective."""

    #: Optimiser steps of the learned kernel.
    steps: int = setting(200, check=_steps)
    #: Learning rate of the optimiser (Adam).
    lr: float = setting(0.05, check=positive)
    #: The held-out loss: cosine (1 - cos of the angle, blind to shrinkage) or mse.
    loss: Literal["cosine", "mse"] = "cosine"
    #: Angular sectors of the monitor split; every other one is the monitor (0: no monitor,
    #: the objective sees every held-out image and nothing stops early).
    monitor_sectors: int = setting(8, check=_sectors)
    #: Evaluations without a new best monitor loss before stopping (None: run every step; the
    #: best-monitor parameters are still the ones returned).
    patience: Optional[int] = setting(30, check=optional_positive_int)
    #: Weight of the mean squared distance of the log-bandwidths to their start.
    weight_decay: float = setting(0.0, check=_non_negative)
    #: Learning-rate drops allowed on a non-finite loss (see rgbdpose.regression.weighting.learned).
    max_lr_drops: int = setting(3, check=positive_int)

    def __post_init__(self) -> None:
        validate(self, "regression.guard")


@dataclass(frozen=True)
class LearnedSettings:
    """The optimiser of learned MKL (docs/regression.md)."""

    #: Optimiser steps of learned MKL (L-BFGS iterations, or Adam steps).
    steps: int = setting(300, check=positive_int)
    #: Learn λ with η (by gradient on the objective, inside LEARNED_RANGES; false: λ = regression.alpha,
    #: the closed-form methods' λ). Off by default: chosen on the development panel (docs/learning.md).
    learn_alpha: bool = False
    #: Learn the two kernels' bandwidth scales with η (off by default, as learn_alpha).
    learn_bandwidths: bool = False
    #: Evaluations of the exact visual kernel in the search of its scale (each one pass over
    #: the feature pairs, and one Adam run of `steps` (the first) or `steps` / 2 (the others)).
    scale_evaluations: int = setting(5, check=positive_int)
    #: The held-out objective: mse (of the unit-circle targets) or cosine (1 - cos of the
    #: angle between prediction and target: blind to shrinkage, like the pose error).
    loss: Literal["mse", "cosine"] = "cosine"
    #: Strength τ of a prior centred on a closed-form weighting: the objective gains
    #: τ·‖η − η₀‖² with η₀ the `prior` weights of the training kernels, and η starts at η₀
    #: (0: no prior, η starts uniform). 1 was chosen on the weighting development panel
    #: (configs/protocol/weighting-dev.yaml, of 0, 1, 3, 10; docs/learning.md).
    prior_strength: float = setting(1.0, check=_non_negative)
    #: The closed-form weighting η₀ of the prior (rgbdpose.regression.weighting.closed_form.CLOSED_FORM_WEIGHTS).
    prior: Literal["f-measure", "average", "centered-alignment", "alignf"] = "f-measure"
    #: What the values are learned on: heldout (the held-out loss under regression.heldout,
    #: cross-elevation folds by default) | loo (the closed-form leave-one-out loss of all
    #: training images) | marginal-likelihood (the Gaussian-process evidence of all training
    #: images, Rasmussen & Williams 2006 ch. 5; `loss` unused). docs/learning.md.
    objective: Literal["heldout", "loo", "marginal-likelihood"] = "heldout"
    #: Keep λ and the bandwidth scales inside rgbdpose.regression.weighting.learned.LEARNED_RANGES (a
    #: smooth reparametrisation; false: unbounded log-parameters, the earlier behaviour).
    bounded: bool = True

    def __post_init__(self) -> None:
        validate(self, "regression.learned")


@dataclass(frozen=True)
class RegressionSettings:
    """How every method's hyperparameters are chosen, on held-out training data only."""

    #: grid: every method chooses λ (relative to its kernel's mean diagonal, from alpha_grid)
    #: and the bandwidth scales of its kernels on the held-out training error; fixed: λ = alpha
    #: and the fixed bandwidth scales for every method (the earlier protocol).
    tuning: Literal["grid", "fixed"] = "fixed"
    #: The λ grid of tuning=grid (relative to each kernel's mean diagonal).
    alpha_grid: Tuple[float, ...] = setting(DEFAULT_ALPHA_GRID, check=positive_list)
    #: The ridge penalty λ (alpha, as in scikit-learn's KernelRidge) with tuning=fixed, and the
    #: start of learned MKL's λ.
    alpha: float = setting(0.01, check=positive)
    #: Held-out scheme of the selection, MKL-M and learned weights: cross-elevation (fit on one
    #: training elevation, score the other) | loo (exact leave-one-out) | kfold (cv folds) |
    #: yaw-blocks (cv folds of yaw blocks within each training video, staggered across videos so
    #: that a held-out image's yaw stays in training at the other elevation).
    heldout: Literal["cross-elevation", "loo", "kfold", "yaw-blocks"] = "cross-elevation"
    #: Folds of heldout=kfold and heldout=yaw-blocks.
    cv: int = setting(5, check=positive_int)
    #: Yaw arcs per training video of heldout=yaw-blocks (arc a of the r-th video goes to fold
    #: (a + r) mod cv); more arcs keep a held-out image's own-elevation neighbours nearer in yaw.
    yaw_arcs: int = setting(8, check=positive_int)
    #: Where the alignment weightings (mkl-f, mkl-ca, mkl-alignf) read their scores: training (the
    #: in-sample training kernels, as the paper) | heldout (the held-out folds' rows against their
    #: training columns, embedded like a test image; needs heldout cross-elevation or kfold).
    weight_rows: Literal["training", "heldout"] = "training"
    #: PWMK's δ (mkl-pwmk, Tanabe et al. 2008): η_m ∝ acc_m − δ·min_h acc_h, in [0, 1]; 0 is MKLpy's
    #: default (weights proportional to held-out accuracy), 1 gives the worse kernel weight 0.
    pwmk_delta: float = setting(0.0, check=_unit_closed)
    #: mkl-select's fusion step: the fused kernel replaces the reference single kernel only when its
    #: held-out error is lower by more than this many standard errors of the paired per-image
    #: difference (1: the one-standard-error rule; 0: the lower error; negative: fused unless the
    #: single kernel wins by that much). -0.5 chosen on configs/protocol/v4-dev.yaml.
    select_margin: float = setting(-0.5, check=_finite)
    #: mkl-select's single-kernel step: the visual kernel K is the reference unless the depth kernel's
    #: held-out error is lower by more than this many standard errors (0: the lower error, protocol
    #: v3's rule). 2 chosen on configs/protocol/v4-dev.yaml.
    select_single_margin: float = setting(2.0, check=_finite)
    #: mkl-gated: a kernel keeps its F-measure weight only when its centred alignment with the yaw
    #: targets (first or second circular harmonic) beats a label-permutation null at this level
    #: (Bonferroni over the two harmonics; rgbdpose.regression.weighting.gate).
    gate_level: float = setting(0.05, check=_open_unit)
    #: mkl-gated: label permutations of the test (a fixed seed, 0: the same permutations in every run).
    gate_permutations: int = setting(200, check=positive_int)
    #: mkl-gated-shift: where both kernels pass the gate, η moves from the F-measure's to the η of
    #: least held-out error (a 101-point grid) only if that η gives the visual kernel more weight
    #: and lowers the mean held-out angular error by more than this many degrees. 4 chosen on the
    #: seen renders of panels v5 and v6 (the middle of the plateau 3.5-5; docs/learning.md).
    shift_threshold_deg: float = setting(4.0, check=_non_negative)
    #: mkl-checked-shift: a gate closure stands only if the kept kernel's mean held-out angular
    #: error is below chance (90 degrees) by more than this many degrees; else the F-measure's
    #: weights. 8 is about 2.6 standard deviations of the held-out error of kernels at chance (the
    #: ball: 91.0 ± 3.1 over 24 closures on seen renders) and the middle of the plateau 79-84
    #: (docs/learning.md, "After protocol v7", probe 5).
    gate_chance_margin_deg: float = setting(8.0, check=_non_negative)
    #: Widen an axis of the grid search (λ, a bandwidth scale) while its best value is on an
    #: edge, up to documented hard limits (rgbdpose.regression.search.grid.SEARCH_LIMITS).
    widen_at_edges: bool = True
    learned: LearnedSettings = field(default_factory=LearnedSettings)
    #: mkl-ard's optimiser and guard (docs/learning.md): Adam steps from mkl-learned's solution,
    #: early-stopped on the monitor split. Few steps by default: one step costs seconds at 300
    #: training images (37.6 s at 600, docs/learning.md), and mkl-learned runs first.
    ard: GuardSettings = field(default_factory=partial(GuardSettings, steps=20, patience=10))
    #: mkl-depth-e2e's optimiser and guard: a step is two dense eigensolves of the folds (cheap).
    depth_e2e: GuardSettings = field(default_factory=GuardSettings)

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha_grid", tuple(float(a) for a in self.alpha_grid))
        validate(self, "regression")

    def to_dict(self) -> dict:
        return to_dict(self)


#: The choices of ``regression.heldout`` (also checked by the held-out helpers).
HELDOUT_SCHEMES = choices(RegressionSettings, "heldout")
