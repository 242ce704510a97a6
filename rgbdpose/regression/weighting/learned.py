"""Kernel weights learned by gradient through the ridge solve, optionally with λ and the bandwidths.

The objective is the held-out MSE, mean_i ‖v_i − v̂_i‖², of kernel ridge on Σ_m η_m K_m(σ_m)
(the cross-elevation scheme by default, see :mod:`rgbdpose.regression.heldout.paths`; why, in
docs/method.md §6). The parameters are unconstrained (gpytorch style): η = softmax(logits) on
the simplex, λ = exp(log λ) and each bandwidth scale = exp(log scale), with no bound: the
kernel stage builds exact kernels at any scale (:func:`rgbdpose.kernels.exact_set_kernel`).

* :func:`learn_hyperparameters` takes the kernels from a builder ``build(scales) -> [K_1, ...,
  K_P]`` that is differentiable in the scales, so it needs nothing of how the kernels are made.
* :func:`learned_weights` is the case of fixed kernels: η (and optionally λ) only, with the
  closed-form weightings of :mod:`rgbdpose.regression.weighting.closed_form` as possible starting points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import torch
from torch import Tensor

from rgbdpose.profiling import stage

from rgbdpose.regression.heldout.schemes import LeaveOneOut
from rgbdpose.regression.kernel_sum import simplex_logits, weighted_sum
from rgbdpose.regression.weighting.descent import ADAM_LR, check_schedule, adam_descent, lbfgs_descent  # noqa: F401 (adam_descent re-exported)
from rgbdpose.regression.weighting.closed_form import CLOSED_FORM_WEIGHTS
from rgbdpose.regression.weighting.objectives import LEARNED_RANGES, BoundedLog, heldout_loss, marginal_likelihood_loss
from rgbdpose.regression.settings import LearnedSettings, RegressionSettings
from rgbdpose.regression.validation import check_kernels_and_targets, working_dtype

__all__ = [
    "LEARNED_RANGES",
    "BoundedLog",
    "marginal_likelihood_loss",
    "heldout_loss",
    "LearnedHyperparameters",
    "LearningOptions",
    "learn_hyperparameters",
    "LearnedWeights",
    "learned_weights",
]

@dataclass(frozen=True)
class LearnedHyperparameters:
    """Result of :func:`learn_hyperparameters`: final η, λ, scales and the per-step history."""

    weights: Tensor
    alpha: float
    scales: list
    history: dict = field(default_factory=dict)


@dataclass(frozen=True)
class LearningOptions:
    """The start and the optimiser of :func:`learn_hyperparameters`, checked where they are made.

    Attributes:
        n_kernels: P.
        alpha: the initial λ.
        scales: initial bandwidth scales (one per entry ``build`` takes), learned as log-scales
            with no bound: ``build`` must give kernels that are exact and differentiable at any
            positive scale.
        learn_alpha, learn_scales: which of λ and the scales are learned (η always is).
        steps, lr: Adam steps and learning rate.
        max_lr_drops: on a non-finite loss the step is undone and the lr drops 10×, this often.
        init_weights: ``(P,)`` non-negative starting η (uniform when None).
        loss: ``"mse"`` or ``"cosine"`` (see :func:`heldout_loss`).
        optimizer: ``"adam"`` (``steps`` steps at ``lr``) or ``"lbfgs"`` (at most ``steps``
            iterations with a strong-Wolfe line search, ending where the gradient or the step
            vanishes; ``lr`` unused; the history has one entry per loss evaluation).
        objective: ``"heldout"`` (the held-out ``loss`` of the scheme's residuals) or
            ``"marginal-likelihood"`` (:func:`marginal_likelihood_loss` of the whole training
            kernel; not with folds).
        bounds: None (λ and the scales as unbounded log-parameters) or ``{"alpha_rel": (lo,
            hi), "scale": (lo, hi)}`` (e.g. :data:`LEARNED_RANGES`): each value a
            :class:`BoundedLog`; λ's range is relative to the mean diagonal of the fused
            training kernel at the start (fixed for the run, so λ's gradient is λ's own).
        prior: ``(η₀, τ)``: the objective gains ``τ ‖η − η₀‖²`` (a Gaussian prior on η centred
            on η₀, e.g. the F-measure weights; MAP instead of maximum held-out fit).
    """

    n_kernels: int
    alpha: float = RegressionSettings.alpha
    scales: Sequence[float] = ()
    learn_alpha: bool = True
    learn_scales: bool = True
    steps: int = LearnedSettings.steps
    lr: float = ADAM_LR
    max_lr_drops: int = 3
    init_weights: Tensor | None = None
    loss: str = "mse"
    optimizer: str = "adam"
    objective: str = "heldout"
    bounds: dict | None = None
    prior: tuple[Tensor, float] | None = None

    def __post_init__(self) -> None:
        check_schedule(self.steps, self.lr, self.alpha)
        if self.optimizer not in ("adam", "lbfgs"):
            raise ValueError(f"expected optimizer 'adam' or 'lbfgs', got {self.optimizer!r}")
        if self.objective not in ("heldout", "marginal-likelihood"):
            raise ValueError(f"expected objective 'heldout' or 'marginal-likelihood', got {self.objective!r}")


class _Parameters:
    """The unconstrained parameters of one :func:`learn_hyperparameters` run (gpytorch style: η =
    softmax(logits), λ and the scales as log-parameters, bounded by :class:`BoundedLog` with
    ``bounds``) and the values they map to."""

    def __init__(self, o: LearningOptions, dev, build: Callable, heldout):
        self.o, self.dev = o, dev
        if o.init_weights is None:
            logits = torch.zeros(o.n_kernels, dtype=torch.float64, device=dev)
        else:
            logits = simplex_logits(torch.as_tensor(o.init_weights, dtype=torch.float64, device=dev), o.n_kernels)
        self.logits = logits.requires_grad_(True)
        if o.bounds is not None:
            with torch.no_grad():  # λ's range is relative to the fused kernel's mean diagonal at the start
                built0 = build([torch.tensor(float(x), dtype=torch.float64, device=dev) for x in o.scales])
                diag0 = heldout.fused_mean_diag(built0, self.combine)
            diag0 = float(diag0)
            if not (math.isfinite(diag0) and diag0 > 0):
                raise ValueError(f"learn_hyperparameters: the fused kernel's mean diagonal is {diag0!r}, not > 0")
            self.alpha_map = BoundedLog(o.bounds["alpha_rel"][0] * diag0, o.bounds["alpha_rel"][1] * diag0)
            self.scale_map = BoundedLog(*o.bounds["scale"])
            alpha0, scales0 = self.alpha_map.free(o.alpha), [self.scale_map.free(x) for x in o.scales]
        else:
            alpha0, scales0 = math.log(o.alpha), [math.log(x) for x in o.scales]
        self.free_alpha = torch.tensor(alpha0, dtype=torch.float64, device=dev, requires_grad=o.learn_alpha)
        self.free_scales = [torch.tensor(x, dtype=torch.float64, device=dev, requires_grad=o.learn_scales)
                            for x in scales0]
        self.learned = [self.logits] + ([self.free_alpha] if o.learn_alpha else []) + (
            self.free_scales if o.learn_scales else [])
        tau = 0.0 if o.prior is None else float(o.prior[1])
        self.tau = tau
        self.eta0 = None if tau == 0.0 else torch.as_tensor(o.prior[0], dtype=torch.float64, device=dev)

    def weights(self) -> Tensor:
        return torch.softmax(self.logits, 0)

    def combine(self, ks) -> Tensor:
        return weighted_sum([k.to(torch.float64) for k in ks], self.weights())

    def alpha(self) -> Tensor:
        # a fixed λ is used as given (exp(log λ) is not bit-exact)
        if not self.o.learn_alpha:
            return torch.tensor(float(self.o.alpha), dtype=torch.float64, device=self.dev)
        return self.alpha_map.value(self.free_alpha) if self.o.bounds is not None else self.free_alpha.exp()

    def scales(self) -> list[Tensor]:
        if not self.o.learn_scales:  # a fixed scale is used as given
            return [torch.tensor(float(x), dtype=torch.float64, device=self.dev) for x in self.o.scales]
        return [self.scale_map.value(x) if self.o.bounds is not None else x.exp() for x in self.free_scales]

    def penalty(self) -> Tensor | float:
        return 0.0 if self.eta0 is None else self.tau * (self.weights() - self.eta0).square().sum()

    def ends(self, history: dict) -> tuple[float, list[float]]:
        """The final λ and scales; with bounds, their ranges and whether they ended on an edge go in ``history``."""
        alpha_end, scales_end = float(self.alpha().detach()), [float(s.detach()) for s in self.scales()]
        if self.o.bounds is not None:
            a, s = self.alpha_map, self.scale_map
            history["bounds"] = {"alpha": [math.exp(a.lo), math.exp(a.hi)], "scale": [math.exp(s.lo), math.exp(s.hi)]}
            history["on_edge"] = {"alpha": self.o.learn_alpha and a.on_edge(alpha_end),
                                  "scales": [self.o.learn_scales and s.on_edge(x) for x in scales_end]}
        return alpha_end, scales_end


def learn_hyperparameters(
    build: Callable[[list[Tensor]], Sequence[Tensor]],
    targets: Tensor,
    heldout,
    options: LearningOptions,
) -> LearnedHyperparameters:
    """Adam (or L-BFGS) on the held-out loss (or the marginal likelihood) over (η, λ, scales).

    Args:
        build: maps a list of scalar scale tensors to what ``heldout`` scores: P whole training
            kernels ``(n, n)`` (:class:`rgbdpose.regression.heldout.schemes.LeaveOneOut`,
            ``LeaveGroupsOut``), or per-fold ``(train index, held-out index, [P K_tr], [P K_ho])``
            (:class:`rgbdpose.regression.heldout.fold_kernels.FoldKernels`).
        targets: ``(n, 2)`` unit-circle targets.
        heldout: the held-out scheme whose residuals the loss reads.
        options: :class:`LearningOptions` (the start, what is learned, the optimiser).

    Returns:
        :class:`LearnedHyperparameters`; with ``options.bounds``, ``history["on_edge"]`` says which
        of λ and the scales ended within ``EDGE_FRACTION`` of an end of their range.
    """
    o = options
    if o.objective == "marginal-likelihood" and not heldout.whole_kernels:
        raise ValueError("the marginal likelihood is of the full training kernel: build must not return folds")
    V = targets.detach().to(torch.float64)
    p = _Parameters(o, V.device, build, heldout)

    def loss_fn() -> Tensor:
        built = build(p.scales())
        if o.objective == "marginal-likelihood":
            return marginal_likelihood_loss(p.combine(built), V, p.alpha()) + p.penalty()
        return heldout_loss(heldout.residuals(built, p.combine, V, p.alpha()), V, o.loss) + p.penalty()

    history: dict[str, list] = {"loss": [], "weights": [], "alpha": [], "scales": [], "lr": []}

    def record(loss: Tensor, lr_now: float) -> None:
        history["loss"].append(float(loss.detach()))
        history["weights"].append(p.weights().detach().cpu().tolist())
        history["alpha"].append(float(p.alpha().detach()))
        history["scales"].append([float(s.detach()) for s in p.scales()])
        history["lr"].append(lr_now)

    if o.optimizer == "lbfgs" and o.steps > 0:
        lbfgs_descent(p.learned, loss_fn, record, o.steps)
    else:
        adam_descent(p.learned, loss_fn, record, o.steps, float(o.lr), o.max_lr_drops)
    history["optimizer"] = o.optimizer
    history["criterion"] = o.objective  # ("objective" is a guarded descent's curve, rgbdpose.report.learning_curves)
    alpha_end, scales_end = p.ends(history)
    return LearnedHyperparameters(weights=p.weights().detach(), alpha=alpha_end, scales=scales_end, history=history)


@dataclass(frozen=True)
class LearnedWeights:
    """Result of :func:`learned_weights`.

    Attributes:
        weights: `(P,)` final η (detached).
        alpha: final ridge λ (the given one unless ``learn_alpha``).
        history: per evaluation (``steps`` + 1 entries, the last one at the returned
            parameters): ``"loss"`` (held-out MSE), ``"weights"`` (η as lists), ``"alpha"``,
            and ``"lr"``.
    """

    weights: Tensor
    alpha: float
    history: dict = field(default_factory=dict)


def _initial_weights(init: str | Tensor, ks: list[Tensor], V: Tensor, alpha: float, heldout, seed: int) -> Tensor | None:
    """The starting η of :func:`learned_weights` (None: uniform)."""
    if isinstance(init, Tensor):
        return init
    if init == "uniform":
        return None
    if init == "random":
        g = torch.Generator().manual_seed(int(seed))
        return torch.softmax(0.1 * torch.randn(len(ks), generator=g, dtype=torch.float64), 0)
    if init in CLOSED_FORM_WEIGHTS:
        return CLOSED_FORM_WEIGHTS[init](ks, V, alpha, heldout)
    raise ValueError(
        f"expected init 'uniform', 'random', one of {sorted(CLOSED_FORM_WEIGHTS)} or a (P,) tensor, got {init!r}"
    )


@stage("kernel_weights")
def learned_weights(
    kernels: Sequence[Tensor],
    targets: Tensor,
    alpha: float = RegressionSettings.alpha,
    heldout: LeaveOneOut = LeaveOneOut(),
    steps: int = LearnedSettings.steps,
    lr: float = ADAM_LR,
    seed: int = 0,
    learn_alpha: bool = False,
    init: str | Tensor = "uniform",
    max_lr_drops: int = 3,
) -> LearnedWeights:
    """Learns η = softmax(raw logits) (and optionally λ = exp(log λ)) of fixed kernels by Adam.

    The loss is the held-out MSE, mean_i ‖v_i − v̂_i‖², of kernel ridge on Σ η_m K_m, under the
    scheme ``heldout``: :class:`rgbdpose.regression.heldout.schemes.LeaveGroupsOut` (leave-one-group-out
    residuals; with the video ids the cross-elevation default of a run, docs/method.md §6) or
    :class:`rgbdpose.regression.heldout.schemes.LeaveOneOut` (the exact closed-form leave-one-out
    residuals).

    On a non-finite loss the parameters go back to the last finite step and the learning rate
    drops 10×; after ``max_lr_drops`` drops a ``FloatingPointError`` is raised. Runs are
    deterministic for a given ``seed`` (which only matters for ``init="random"``).

    Args:
        kernels: P kernels `(n, n)` (normalise them first).
        targets: `(n, 2)` targets V.
        alpha: ridge λ (the initial value when ``learn_alpha``).
        heldout: the held-out scheme (also that of ``init="m-measure"``).
        steps: Adam steps.
        lr: Adam learning rate.
        seed: seeds ``init="random"``.
        learn_alpha: also learn λ.
        init: ``"uniform"``, ``"random"`` (seeded small logits), a name of
            ``CLOSED_FORM_WEIGHTS`` (``"f-measure"``, ``"m-measure"``, ``"centered-alignment"``,
            ``"average"``), or a `(P,)` tensor of non-negative weights.
        max_lr_drops: learning-rate drops allowed on divergence before giving up.

    Returns:
        :class:`LearnedWeights`.
    """
    ks, V = check_kernels_and_targets(kernels, targets)
    check_schedule(steps, lr, alpha)
    dt = working_dtype(ks[0])
    stack = torch.stack([k.detach().to(dt) for k in ks])
    V = V.detach().to(dt)
    init_w = _initial_weights(init, ks, V, alpha, heldout, seed)
    options = LearningOptions(
        n_kernels=len(ks), alpha=float(alpha), learn_alpha=learn_alpha, learn_scales=False, steps=steps, lr=lr,
        max_lr_drops=max_lr_drops, init_weights=None if init_w is None else init_w.detach().to(torch.float64),
    )  # fmt: skip
    res = learn_hyperparameters(lambda _scales: list(stack), V, heldout, options)
    history = {k: res.history[k] for k in ("loss", "weights", "alpha", "lr")}
    return LearnedWeights(weights=res.weights.to(dtype=dt, device=ks[0].device), alpha=res.alpha, history=history)
