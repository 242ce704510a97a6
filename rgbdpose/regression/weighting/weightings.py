"""How a method's (rgb, depth) kernel weights η are obtained: the weighting object of its registry row.

A :class:`Weighting` gives its weights at the configured λ (:meth:`Weighting.weights`) and, for a
grid search, the held-out error of every relative λ at one pair of bandwidth scales
(:meth:`Weighting.candidate_errors`). The held-out predictions behind them come from the
held-out kernels they are handed (:mod:`rgbdpose.regression.heldout.schemes`): exact leave-one-out
on the whole kernels, or the folds of a grouped scheme, through one interface. The searches and regressors that use these objects are
:mod:`rgbdpose.regression.search.searches`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from rgbdpose.regression.weighting.alignment import HELDOUT_SCORED, heldout_alignment_weights, one_se_choice, performance_weights
from rgbdpose.regression.heldout.paths import path_angular_error, path_image_errors
from rgbdpose.regression.heldout.schemes import LeaveOneOut
from rgbdpose.regression.ridge.estimators import mean_diag, mkr_mean_diag
from rgbdpose.regression.weighting.closed_form import CLOSED_FORM_WEIGHTS, m_measure_from_mse
from rgbdpose.regression.weighting.gate import gated_weights
from rgbdpose.regression.settings import RegressionSettings

__all__ = [
    "Weighting", "FixedWeighting", "ClosedFormWeighting", "MMeasureWeighting", "JointWeighting",
    "LearnedWeighting", "NoWeighting", "PerformanceWeighting", "SelectWeighting", "GatedWeighting", "image_errors",
    "gate_closed_form", "ShiftWeighting", "CheckedShiftWeighting", "CHANCE_ERROR_DEG", "SHIFT_GRID_POINTS",
]


# ------------------------------------------------------------------ held-out helpers
def _m_measure(held, V, alphas_of, memo=None) -> tuple[torch.Tensor, torch.Tensor]:
    """M-measure weights ``(L, 2)`` at every λ of the grid (Qiu & Lane 2009: η_m ∝ Σ_h M_h − M_m, with
    M_m the held-out MSE of kernel m alone), and the MSEs.

    ``memo``: ``(key of K, key of G, store)``: kernel m's MSE path is kept in ``store`` under its
    key (a grid search keys K by its visual scale and G by its depth scale, so a 5 x 5 grid makes
    10 single-kernel paths, not 50)."""
    mse = []
    for m, k in enumerate((held.K, held.G)):
        key = None if memo is None else (m, memo[m])
        if key is not None and key in memo[2]:
            mse.append(memo[2][key])
            continue
        pred = held.kernel_path(m, V, alphas_of(k))
        mse.append((pred - V).pow(2).sum(-1).mean(-1))
        if key is not None:
            memo[2][key] = mse[-1]
    mse = torch.stack(mse, 1)
    return m_measure_from_mse(mse), mse


def _combined_errors(held, V, rel, w) -> tuple[list, list]:
    """Held-out errors of the kernel ridge on ``w``-weighted kernels at every relative λ of ``rel``
    (relative to the whole training kernel's mean diagonal)."""
    return path_angular_error(held.relative_path(w, V, rel), V).tolist(), [w] * len(rel)


# ------------------------------------------------------------------ weightings
class Weighting:
    """How a method's (rgb, depth) kernel weights are obtained.

    Attributes:
        name: the weighting's name in the registry and the docs (``"f-measure"``, ...).
        heldout: the weights read held-out errors, so the fit needs the held-out folds.
        combines: the weights combine the kernels into one (a point η_rgb on the (rgb, depth) line).
    """

    name: ClassVar[str] = ""
    heldout: ClassVar[bool] = False
    combines: ClassVar[bool] = True

    def weights(self, held, V, alpha: float, settings=None) -> torch.Tensor | None:
        """The ``(2,)`` weights at the configured λ, or None when the method combines no kernels.

        ``held``: the training kernels ``(held.K, held.G)`` at one scale pair with their held-out
        scheme (:class:`rgbdpose.regression.heldout.schemes.LeaveOneOutKernels` or ``FoldPairs``);
        ``settings``: the regression settings, for a weighting with options of its own."""
        raise NotImplementedError(f"the {self.name!r} weighting has no weights at a fixed λ")

    def reads_heldout(self, settings) -> bool:
        """Whether, under these regression settings, the weights read held-out predictions."""
        return self.heldout

    def candidate_errors(self, held, V, rel: torch.Tensor, alpha: float, memo=None,
                         settings=None) -> tuple[list, list]:
        """Held-out errors (degrees) and weights at every relative λ of ``rel`` for one scale pair.

        The default: the weights at the configured ``alpha``, then the combined kernel's path.
        ``memo``: ``(visual scale, depth scale, dict)`` of a grid search, where a weighting may keep
        what one kernel alone determines across the candidates (the same dict for the whole search).
        """
        return _combined_errors(held, V, rel, self.weights(held, V, alpha, settings))


@dataclass(frozen=True)
class FixedWeighting(Weighting):
    """Constant weights (the single-kernel and nearest-pose methods)."""

    values: tuple[float, float]
    name: ClassVar[str] = "fixed"
    combines: ClassVar[bool] = False

    def weights(self, held, V, alpha, settings=None):
        return torch.tensor(self.values, dtype=torch.float64)


@dataclass(frozen=True)
class ClosedFormWeighting(Weighting):
    """Weights from the kernels and targets alone, by name in
    :data:`rgbdpose.regression.weighting.closed_form.CLOSED_FORM_WEIGHTS` (F-measure, average, centred alignment,
    alignf). Under ``regression.weight_rows=heldout`` the alignment weightings are scored on the
    folds' held-out rows, embedded like a test image (:func:`heldout_alignment_weights`)."""

    name: str

    def reads_heldout(self, settings) -> bool:
        return _heldout_scored(self.name, settings)

    def weights(self, held, V, alpha, settings=None):
        if _heldout_scored(self.name, settings):
            return heldout_alignment_weights(self.name, held.alignment_blocks(V, self.name))
        return CLOSED_FORM_WEIGHTS[self.name]([held.K, held.G], V, alpha, LeaveOneOut())


def _heldout_scored(name: str, settings) -> bool:
    return settings is not None and settings.weight_rows == "heldout" and name in HELDOUT_SCORED


@dataclass(frozen=True)
class MMeasureWeighting(Weighting):
    """The M-measure (Qiu & Lane 2009): each kernel's held-out ridge MSE; in a grid search the
    weights are recomputed at every λ from the two single-kernel paths."""

    name: ClassVar[str] = "m-measure"
    heldout: ClassVar[bool] = True

    def weights(self, held, V, alpha, settings=None):
        return _m_measure(held, V, lambda k: [alpha])[0][0]

    def candidate_errors(self, held, V, rel, alpha, memo=None, settings=None):
        # the weights at every λ from the two single-kernel paths (each kept for the other
        # candidates at its scale), then the combined kernel's held-out error at that λ
        lam = tuple(rel.tolist())
        keys = None if memo is None else ((memo[0], lam), (memo[1], lam), memo[2])
        w_all, _ = _m_measure(held, V, lambda k: rel * mean_diag(k), keys)
        err = [float(path_angular_error(held.relative_path(w_all[j], V, rel[j:j + 1]), V)[0]) for j in range(len(rel))]
        return err, list(w_all)


@dataclass(frozen=True)
class JointWeighting(Weighting):
    """No weights: MKR's joint ridge on [K | G] (paper eq. 3); held out on its effective kernel."""

    name: ClassVar[str] = "joint"
    combines: ClassVar[bool] = False

    def weights(self, held, V, alpha, settings=None):
        return None

    def candidate_errors(self, held, V, rel, alpha, memo=None, settings=None):
        err = path_angular_error(held.mkr_path(V, rel * mkr_mean_diag(held.K, held.G)), V)
        return err.tolist(), [None] * len(rel)


def image_errors(held, V, alpha: float, w) -> torch.Tensor:
    """Held-out angular error (degrees) of each training image, ``(n,)``, for the ridge at λ on the
    ``w``-weighted kernels (a single kernel where ``w`` is a corner: its kernel alone is solved)."""
    return path_image_errors(held.path(w, V, [alpha]), V)[0]


@dataclass(frozen=True)
class PerformanceWeighting(Weighting):
    """PWMK (Tanabe et al. 2008; MKLpy's ``PWMK``): each kernel weighted by its own held-out pose
    accuracy 1 − Δθ/180 at λ, ``η_m ∝ acc_m − δ min_h acc_h`` (δ: ``regression.pwmk_delta``)."""

    name: ClassVar[str] = "performance"
    heldout: ClassVar[bool] = True

    def weights(self, held, V, alpha, settings=None):
        delta = (settings or RegressionSettings()).pwmk_delta
        acc = torch.stack([1.0 - image_errors(held, V, alpha, w).mean() / 180.0
                           for w in ((1.0, 0.0), (0.0, 1.0))])
        return performance_weights(acc, delta)


@dataclass(frozen=True)
class SelectWeighting(Weighting):
    """The one-standard-error rule over weightings, on the held-out training images: the visual
    kernel alone unless the depth kernel beats it there by more than
    ``regression.select_single_margin`` standard errors of the paired per-image difference (then
    the depth kernel), and that single kernel unless the ``fused`` closed-form weighting beats it
    by more than ``regression.select_margin`` standard errors; so a kernel that adds nothing on
    held-out data can get weight exactly 0."""

    fused: str = "f-measure"
    name: ClassVar[str] = "select"
    heldout: ClassVar[bool] = True

    def weights(self, held, V, alpha, settings=None):
        return self.choose(held, V, alpha, settings)[0]

    def choose(self, held, V, alpha, settings=None) -> tuple[torch.Tensor, dict]:
        """The weights and the rule's numbers: the fused weights, each candidate's per-image held-out
        errors ``(3, n)`` (visual, depth, fused) and their means, the gain and its SE."""
        settings = settings or RegressionSettings()
        fused = ClosedFormWeighting(self.fused).weights(held, V, alpha, settings).to(torch.float64)
        cands = [torch.tensor([1.0, 0.0], dtype=torch.float64), torch.tensor([0.0, 1.0], dtype=torch.float64), fused]
        errors = torch.stack([image_errors(held, V, alpha, w) for w in cands])
        chosen, info = one_se_choice(errors, fused=2, singles=[0, 1], margin=settings.select_margin,
                                     single_margin=settings.select_single_margin)
        return cands[chosen], dict(info, fused_weights=fused.tolist(), mean_errors=errors.mean(1).tolist(),
                                   errors=errors)


@dataclass(frozen=True)
class GatedWeighting(Weighting):
    """The ``base`` closed-form weights, with weight exactly 0 for a kernel whose alignment with the
    yaw targets a label-permutation test does not tell from chance (``regression.gate_level``,
    ``regression.gate_permutations``; :mod:`rgbdpose.regression.weighting.gate`). Reads the
    in-sample training kernels only, as the F-measure does."""

    base: str = "f-measure"
    name: ClassVar[str] = "gated"

    def weights(self, held, V, alpha, settings=None):
        return self.choose(held, V, alpha, settings)[0]

    def choose(self, held, V, alpha, settings=None) -> tuple[torch.Tensor, dict]:
        """The weights and the test's numbers (alignments, p-values, which kernels passed); the
        permutations are seeded by 0, the same in every run."""
        return gate_closed_form([held.K, held.G], V, alpha, settings, self.base)


def gate_closed_form(kernels, V, alpha: float, settings=None, base: str = "f-measure") -> tuple[torch.Tensor, dict]:
    """``base``'s closed-form weights of the training ``kernels``, gated by the permutation test at
    the settings' level and permutation count (seed 0): mkl-gated's weights, and the test
    mkl-gated-learned runs first. Returns ``(weights, info)`` as :func:`gated_weights`, with
    ``info["base_weights"]``."""
    settings = settings or RegressionSettings()
    w0 = CLOSED_FORM_WEIGHTS[base](list(kernels), V, alpha, LeaveOneOut()).to(torch.float64)
    w, info = gated_weights(list(kernels), V, w0, settings.gate_level, settings.gate_permutations, 0)
    return w, dict(info, base_weights=w0.tolist())


#: mkl-gated-shift's grid of η_rgb over [0, 1] (steps of 0.01).
SHIFT_GRID_POINTS = 101


@dataclass(frozen=True)
class ShiftWeighting(Weighting):
    """mkl-gated's weights, then at most one move towards the visual kernel on held-out data.

    Where the gate (:func:`gate_closed_form`) leaves both kernels in, η starts at the F-measure's
    η_F. Over a grid of η_rgb (:data:`SHIFT_GRID_POINTS`) the held-out folds' mean angular error
    is computed at the configured λ; η moves to the grid's least-error η* only when both hold:

    * η* > η_F: the move gives the visual kernel more weight (the visual kernel is the reference,
      as in mkl-select: it is the better single kernel in every variant of every panel so far);
    * the mean held-out error at η* is lower than at η_F by more than
      ``regression.shift_threshold_deg`` degrees.

    Otherwise η stays η_F (mkl-gated's weights). Why one-sided and why a threshold, measured on
    seen renders (docs/learning.md, "mkl-gated-shift"): the cross-elevation folds prefer another η
    than the test video does in most categories, so following them everywhere loses the fusion
    gain, while where the depth kernel's test rows mislead (the 20-neighbour map) the folds' gain
    is several degrees and in the visual kernel's direction; moves towards depth lost on the hard
    renders. Reads the held-out folds (embedded like the test video)."""

    base: str = "f-measure"
    name: ClassVar[str] = "gated-shift"
    heldout: ClassVar[bool] = True

    def weights(self, held, V, alpha, settings=None):
        return self.choose(held, V, alpha, settings)[0]

    def choose(self, held, V, alpha, settings=None) -> tuple[torch.Tensor, dict]:
        """The weights and the rule's numbers: the gate's, η_F, the grid's η*, the held-out errors
        (degrees) at η_F and η*, and whether η moved."""
        settings = settings or RegressionSettings()
        w, info = gate_closed_form([held.K, held.G], V, alpha, settings, self.base)
        if bool((w == 0).any()):  # the gate kept one kernel: nothing to weigh
            return w, dict(info, shifted=False)
        return self._shift(held, V, alpha, settings, w, info)

    def _shift(self, held, V, alpha, settings, w, info) -> tuple[torch.Tensor, dict]:
        """The one-sided held-out move from the fused weights ``w`` (both > 0)."""
        grid = torch.linspace(0.0, 1.0, SHIFT_GRID_POINTS, dtype=torch.float64)
        mean_err = torch.stack([image_errors(held, V, alpha, torch.stack([g, 1.0 - g])).mean() for g in grid])
        err_f = float(image_errors(held, V, alpha, w).mean())
        i = int(torch.argmin(mean_err))
        eta_f, eta_star = float(w[0]), float(grid[i])
        gain = err_f - float(mean_err[i])
        shifted = bool(eta_star > eta_f and gain > settings.shift_threshold_deg)
        out = torch.tensor([eta_star, 1.0 - eta_star], dtype=torch.float64) if shifted else w
        return out, dict(info, shifted=shifted, eta_f=eta_f, eta_star=eta_star, heldout_error_f=err_f,
                         heldout_error_star=float(mean_err[i]))


#: The mean angular error (degrees) of a guess uniform on the circle: |U(-180, 180)| has mean 90.
CHANCE_ERROR_DEG = 90.0


@dataclass(frozen=True)
class CheckedShiftWeighting(ShiftWeighting):
    """mkl-gated-shift whose gate closures are checked on the held-out folds.

    The permutation gate reads the in-sample training kernels, and the visual kernel's eigenmap
    uses the training poses (its pose prior), so the visual kernel passes the gate even where its
    held-out predictions are at chance (the symmetric ball of every panel so far: both kernels at
    chance on held-out data, 91.0 ± 3.1 degrees over 24 closures on seen renders). A closure then
    chooses between two kernels that carry nothing, and only adds noise against the base weights.
    Here a closure stands only when the kernel it keeps carries the yaw on held-out data: its mean
    held-out angular error is below chance (90 degrees, the mean error of a uniform guess) by more
    than ``regression.gate_chance_margin_deg``. Otherwise the gate is set aside: the F-measure's
    weights, then mkl-gated-shift's move, as where both kernels pass. Reads the held-out folds
    (embedded like the test video)."""

    name: ClassVar[str] = "checked-shift"

    def choose(self, held, V, alpha, settings=None) -> tuple[torch.Tensor, dict]:
        """As :meth:`ShiftWeighting.choose`, plus the kept kernel's held-out error and whether the
        closure stood (``closure_checked``: None where the gate kept both kernels)."""
        settings = settings or RegressionSettings()
        w, info = gate_closed_form([held.K, held.G], V, alpha, settings, self.base)
        if not bool((w == 0).any()):
            return self._shift(held, V, alpha, settings, w, dict(info, closure_checked=None))
        kept_error = float(image_errors(held, V, alpha, w).mean())
        if kept_error < CHANCE_ERROR_DEG - settings.gate_chance_margin_deg:
            return w, dict(info, shifted=False, closure_checked=True, kept_heldout_error=kept_error)
        base = torch.as_tensor(info["base_weights"], dtype=torch.float64)
        return self._shift(held, V, alpha, settings, base,
                           dict(info, closure_checked=False, kept_heldout_error=kept_error))


@dataclass(frozen=True)
class LearnedWeighting(Weighting):
    """η on the simplex by gradient descent on a held-out ridge loss (with :class:`LearnedSearch`).

    ``gate``: first :class:`GatedWeighting`'s permutation test on the training kernels (same level,
    permutations and seed); where exactly one kernel passes, that kernel alone (weight exactly 1,
    nothing learned), otherwise the descent as without the gate (``mkl-gated-learned``)."""

    gate: bool = False
    name: ClassVar[str] = "learned"
    heldout: ClassVar[bool] = True


@dataclass(frozen=True)
class NoWeighting(Weighting):
    """No kernels at all (the CNN)."""

    name: ClassVar[str] = "none"
    combines: ClassVar[bool] = False
