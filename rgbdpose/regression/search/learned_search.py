"""Learned MKL's search: η, and with ``learn_alpha`` λ and the depth scale, by L-BFGS on the held-out
objective; with ``learn_bandwidths`` the visual scale by a bracketing secant search on the exact
derivative of that objective (:func:`learn_rgb_scale`, through :func:`fused_heldout_loss`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import torch

from rgbdpose.regression.heldout.schemes import LeaveOneOut
from rgbdpose.regression.search.grid import SEARCH_LIMITS
from rgbdpose.regression.search.result import SearchResult, SearchTask
from rgbdpose.regression.weighting.closed_form import CLOSED_FORM_WEIGHTS
from rgbdpose.regression.weighting.learned import LearningOptions, learn_hyperparameters
from rgbdpose.regression.weighting.objectives import LEARNED_RANGES, heldout_loss, marginal_likelihood_loss
from rgbdpose.regression.weighting.weightings import gate_closed_form

__all__ = ["STATIONARY_RTOL", "learn", "fused_heldout_loss", "learn_rgb_scale"]


def learn(task: SearchTask, kernels, heldout, init_scales) -> SearchResult:
    """Learned MKL on the category's kernels: η (and λ, the scales) from the configured start.

    Args:
        task: the method's :class:`SearchTask`.
        kernels: the category's :class:`rgbdpose.kernels.stage.ImageKernels`.
        heldout: the held-out data; the ``loo`` and ``marginal-likelihood`` objectives read the whole
            training kernels instead.
        init_scales: ``[rgb, depth]`` starting scales of learned bandwidths, or empty (fixed scales).
    """
    s, settings = kernels.settings, task.settings
    learned, V = settings.learned, task.V
    if getattr(task.weighting, "gate", False):
        alone = _gated_single_kernel(kernels, V, settings)
        if alone is not None:
            return SearchResult(weights=alone, alpha=float(settings.alpha), alpha_rel=None,
                                rgb_scale=float(s.rgb_bandwidth_scale), depth_scale=float(s.depth_bandwidth_scale),
                                edges={"alpha": False, "rgb_scale": False, "depth_scale": False}, history=None)
    prior, start = None, None
    if learned.prior_strength > 0:  # η₀ of the training kernels at the configured scales and λ
        eta0 = CLOSED_FORM_WEIGHTS[learned.prior](list(kernels.train()), V, settings.alpha, LeaveOneOut())
        prior, start = (eta0.to(torch.float64), learned.prior_strength), eta0.to(torch.float64)
    if learned.objective != "heldout":
        heldout = LeaveOneOut(kernels)  # leave-one-out and the marginal likelihood read every training image
    options = LearningOptions(
        n_kernels=2, alpha=settings.alpha, learn_alpha=learned.learn_alpha, learn_scales=bool(init_scales),
        steps=learned.steps, loss=learned.loss, optimizer="lbfgs", bounds=LEARNED_RANGES if learned.bounded else None,
        prior=prior, objective="marginal-likelihood" if learned.objective == "marginal-likelihood" else "heldout",
    )  # fmt: skip

    def inner(r, d0, alpha0, weights0, steps):
        at = heldout.builder(r)
        start = replace(options, alpha=alpha0, scales=[d0] if init_scales else [], steps=steps, init_weights=weights0)
        return learn_hyperparameters(lambda sc: at(sc[0] if sc else d0), V, heldout, start)

    if not init_scales:
        res = inner(None, s.depth_bandwidth_scale, settings.alpha, start, learned.steps)
        ends = res.history.get("on_edge") or {"alpha": False}
        return SearchResult(weights=res.weights.cpu(), alpha=float(res.alpha), alpha_rel=None,
                            rgb_scale=float(s.rgb_bandwidth_scale), depth_scale=float(s.depth_bandwidth_scale),
                            edges={"alpha": bool(ends["alpha"]), "rgb_scale": False, "depth_scale": False},
                            history=res.history)
    best, history = learn_rgb_scale(heldout, inner, V, init_scales, settings.alpha, learned)
    res = best["result"]
    ends = res.history.get("on_edge") or {"alpha": False, "scales": [False]}
    return SearchResult(weights=res.weights.cpu(), alpha=float(res.alpha), alpha_rel=None,
                        rgb_scale=best["rgb_scale"], depth_scale=res.scales[0], history=history,
                        edges={"alpha": bool(ends["alpha"]), "rgb_scale": best["on_limit"] or best["unbracketed"],
                               "depth_scale": bool(ends["scales"][0])})


def _gated_single_kernel(kernels, V, settings):
    """The one-hot weights of the only kernel that passes mkl-gated's permutation test (on the
    training kernels at the configured scales), or None where both or neither pass (then η is
    learned as without the gate)."""
    w, info = gate_closed_form(kernels.train(), V, settings.alpha, settings)
    return w.cpu() if sum(info["passed"]) == 1 else None


#: Learned MKL's visual-scale search stops where |dL/du| <= this times the loss: the loss is
#: stationary in u (a step of log 2 would change it by under about 0.01 %), which is also
#: where a kernel of weight ~0 leaves it (a flat loss is not walked to a limit).
STATIONARY_RTOL = 1e-4


def fused_heldout_loss(heldout, built_rgb, built_depth, weights, alpha, V, loss: str,
                       objective: str = "heldout") -> torch.Tensor:
    """Learned MKL's objective from the visual kernels of ``built_rgb`` and the depth kernels of
    ``built_depth`` (both as ``heldout.built`` returns them): the held-out ``loss``, or with
    ``objective="marginal-likelihood"`` the negative log evidence of the whole training kernel."""
    w = weights.to(torch.float64)
    if objective == "marginal-likelihood":
        return marginal_likelihood_loss(heldout.mixed_kernel(built_rgb, built_depth, w), V, alpha)
    return heldout_loss(heldout.mixed_residuals(built_rgb, built_depth, w, V, alpha), V, loss)


def learn_rgb_scale(heldout, inner, V, init_scales, alpha0, learned):
    """The visual log-scale u of learned MKL, by a secant search on the exact dL/du.

    L(u) is the held-out loss after the inner Adam run over (η, log λ, log depth scale) at u.
    At that run's end the inner parameters are stationary, so dL/du is the partial derivative
    (the envelope theorem), computed exactly through :func:`rgbdpose.kernels.exact_set_kernel`
    (its dK/dσ comes with the forward pass). One visual-kernel pass per evaluation: u steps by
    log 2 downhill, the step doubling each time, until the derivative changes sign (a bracket; the
    only limit is ``LEARNED_RANGES["scale"]`` with ``learned.bounded``, else ``SEARCH_LIMITS["scale"]``,
    reported if reached), then regula falsi inside the
    bracket, at most ``learned.scale_evaluations`` evaluations in all, ending early where the
    loss is stationary (``STATIONARY_RTOL``). The evaluation with the lowest loss wins; one
    found before any bracket, at the outermost scale visited, is reported as on an edge (the
    budget, not an optimum, ended the search).
    """
    lo, hi = (math.log(x) for x in (LEARNED_RANGES if learned.bounded else SEARCH_LIMITS)["scale"])
    evals = []

    def evaluate(u):
        r = torch.tensor(math.exp(u), dtype=torch.float64, requires_grad=True)
        built_rgb = heldout.built(r, None)  # the exact visual kernels, with their graph to r
        prev = min((e for e in evals if math.isfinite(e["loss"])), key=lambda e: e["loss"]) if evals else None
        res = inner(math.exp(u), prev["result"].scales[0] if prev else init_scales[1],
                    prev["result"].alpha if prev else alpha0, prev["result"].weights if prev else None,
                    learned.steps if prev is None else max(1, learned.steps // 2))
        d = torch.tensor(res.scales[0], dtype=torch.float64)
        loss = fused_heldout_loss(heldout, built_rgb, heldout.built(math.exp(u), d), res.weights, torch.tensor(res.alpha),
                                  V, learned.loss, learned.objective)
        (g,) = torch.autograd.grad(loss, r)
        e = {"u": u, "rgb_scale": math.exp(u), "loss": float(loss.detach()), "grad_u": float(g) * math.exp(u),
             "result": res, "on_limit": u <= lo + 1e-9 or u >= hi - 1e-9}
        evals.append(e)
        return e

    best, bracketed = _search_scale(evaluate, evals, math.log(init_scales[0]), max(1, learned.scale_evaluations), lo, hi)
    # Without a bracket the search stopped on its budget while the derivative still pointed
    # outward: when the best evaluation is the outermost one, the optimum may lie beyond it, so
    # the value is reported as on an edge (like a limit), not as a choice.
    outer = max(evals, key=lambda e: -math.copysign(1, evals[0]["grad_u"]) * e["u"])
    best["unbracketed"] = not bracketed and not _stationary(evals[-1]) and best is outer
    return best, _scale_history(evals, learned)


def _stationary(e) -> bool:
    return abs(e["grad_u"]) <= STATIONARY_RTOL * abs(e["loss"])  # False for a NaN derivative


def _usable(e) -> bool:
    # a derivative that is not finite (an ill-conditioned solve far out on the scale axis)
    # ends the search at the evaluations made: it can neither bracket nor step
    return math.isfinite(e["grad_u"]) and math.isfinite(e["loss"])


def _search_scale(evaluate, evals: list, u0: float, budget: int, lo: float, hi: float):
    """:func:`learn_rgb_scale`'s walk from ``u0``: doubling steps downhill to a bracket, then regula falsi
    with the Illinois halving, within ``budget`` evaluations (``evals``, appended by ``evaluate``). Returns
    the evaluation of lowest finite loss, and whether a bracket was found."""
    a = evaluate(u0)
    b, step = None, math.log(2.0)
    while len(evals) < budget and _usable(a) and not _stationary(a):
        u = min(hi, max(lo, a["u"] - math.copysign(step, a["grad_u"])))
        if u == a["u"]:
            break  # at a documented limit
        c = evaluate(u)
        if not _usable(c):
            break
        if math.copysign(1, c["grad_u"]) != math.copysign(1, a["grad_u"]):
            b = c
            break
        a, step = c, 2.0 * step  # the steps grow (s x2, x4, x16, ...): a bracket in few passes
    bracketed = b is not None
    side = 0
    while b is not None and len(evals) < budget:
        # regula falsi on dL/du = 0 between a and b, with the Illinois halving against stagnation
        ga, gb = a["grad_u"], b["grad_u"]
        u = (a["u"] * gb - b["u"] * ga) / (gb - ga)
        if abs(u - a["u"]) < 0.02 or abs(u - b["u"]) < 0.02:
            break
        c = evaluate(u)
        if not _usable(c) or _stationary(c):
            break
        if math.copysign(1, c["grad_u"]) == math.copysign(1, ga):
            a, side = c, side - 1
            if side < -1:
                b = dict(b, grad_u=b["grad_u"] / 2)
        else:
            b, side = c, side + 1
            if side > 1:
                a = dict(a, grad_u=a["grad_u"] / 2)
    best = min((e for e in evals if math.isfinite(e["loss"])), key=lambda e: e["loss"])
    return best, bracketed


def _scale_history(evals: list, learned) -> dict:
    """The inner runs' histories end to end, with each evaluation of the visual scale and where its run starts."""
    history = {k: [] for k in ("loss", "weights", "alpha", "scales", "lr")}
    for e in evals:
        for k in ("loss", "weights", "alpha", "lr"):
            history[k] += e["result"].history[k]
        history["scales"] += [[e["rgb_scale"], x[0]] for x in e["result"].history["scales"]]
    starts = [0]
    for e in evals[:-1]:
        starts.append(starts[-1] + len(e["result"].history["loss"]))
    history["rgb_search"] = [dict({k: (e[k] if math.isfinite(e[k]) else None) for k in ("rgb_scale", "loss", "grad_u")},
                                  start=st) for e, st in zip(evals, starts)]
    history["optimizer"] = "lbfgs"  # what one entry of the curves is (a step, or an evaluation)
    history["criterion"] = learned.objective
    return history
