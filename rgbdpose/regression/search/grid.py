"""The search helpers of :class:`rgbdpose.regression.pose.PoseRegressor`: bracketing grid axes and
learned MKL's search of its visual bandwidth.

A grid axis whose best value is on its edge is widened (:func:`widen_axis`) up to documented hard
limits (:data:`SEARCH_LIMITS`); :func:`on_edge` tells what still ends there. Learned MKL's visual
log-scale is a secant search on the exact derivative of its held-out loss
(:func:`learn_rgb_scale`, through :func:`fused_heldout_loss`).
"""

from __future__ import annotations

import math

import torch

from rgbdpose.regression.kernel_sum import weighted_sum
from rgbdpose.regression.heldout.paths import fold_residuals, heldout_residuals
from rgbdpose.regression.weighting.objectives import LEARNED_RANGES, heldout_loss, marginal_likelihood_loss

__all__ = ["SEARCH_LIMITS", "STATIONARY_RTOL", "widen_axis", "on_edge", "fused_heldout_loss", "learn_rgb_scale"]


#: Documented hard limits of a bracketing search: an axis is widened geometrically (λ by a
#: decade of its grid's spacing, a scale by a factor 2) while its best value sits on an edge, up
#: to these bounds. λ is relative to the mean diagonal of the regularised kernel.
SEARCH_LIMITS = {"alpha_rel": (1e-8, 1e4), "scale": (2.0**-6, 2.0**6)}

#: Learned MKL's visual-scale search stops where |dL/du| <= this times the loss: the loss is
#: stationary in u (a step of log 2 would change it by under about 0.01 %), which is also
#: where a kernel of weight ~0 leaves it (a flat loss is not walked to a limit).
STATIONARY_RTOL = 1e-4


def widen_axis(values: list, best, lo: float, hi: float, factor: float, count: int) -> list | None:
    """``values`` widened beyond ``best`` when it is an edge (``count`` steps of ``factor``), or None."""
    v = sorted(values)
    if best == v[0] and v[0] / factor >= lo * (1 - 1e-9):
        return [v[0] / factor**k for k in range(count, 0, -1) if v[0] / factor**k >= lo * (1 - 1e-9)] + v
    if best == v[-1] and v[-1] * factor <= hi * (1 + 1e-9):
        return v + [v[-1] * factor**k for k in range(1, count + 1) if v[-1] * factor**k <= hi * (1 + 1e-9)]
    return None


def on_edge(values, best) -> bool:
    return len(values) > 1 and (best == min(values) or best == max(values))


def fused_heldout_loss(built_rgb, built_depth, weights, alpha, V, on_folds: bool, loss: str,
                       objective: str = "heldout") -> torch.Tensor:
    """Learned MKL's objective from the visual kernels of ``built_rgb`` and the depth kernels of
    ``built_depth`` (both as :meth:`ImageKernels.train` or :meth:`FoldKernels.pairs` return them):
    the held-out ``loss``, or with ``objective="marginal-likelihood"`` the negative log evidence
    of the full training kernel."""
    w = weights.to(torch.float64)
    if not on_folds:
        K = weighted_sum([built_rgb[0], built_depth[1]], w)
        if objective == "marginal-likelihood":
            return marginal_likelihood_loss(K, V, alpha)
        return heldout_loss(heldout_residuals(K, V, alpha, None), V, loss)
    pairs = [(tr, ho, weighted_sum([kr[0], kd[1]], w), weighted_sum([hr[0], hd[1]], w))
             for (tr, ho, kr, hr), (_, _, kd, hd) in zip(built_rgb, built_depth)]
    return heldout_loss(fold_residuals(pairs, V, alpha), V, loss)


def learn_rgb_scale(kernels_at, inner, V, on_folds, init_scales, alpha0, learned):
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
        built_rgb = kernels_at(r, None)  # the exact visual kernels, with their graph to r
        prev = min((e for e in evals if math.isfinite(e["loss"])), key=lambda e: e["loss"]) if evals else None
        res = inner(math.exp(u), prev["result"].scales[0] if prev else init_scales[1],
                    prev["result"].alpha if prev else alpha0, prev["result"].weights if prev else None,
                    learned.steps if prev is None else max(1, learned.steps // 2))
        d = torch.tensor(res.scales[0], dtype=torch.float64)
        loss = fused_heldout_loss(built_rgb, kernels_at(math.exp(u), d), res.weights, torch.tensor(res.alpha), V, on_folds,
                                  learned.loss, learned.objective)
        (g,) = torch.autograd.grad(loss, r)
        e = {"u": u, "rgb_scale": math.exp(u), "loss": float(loss.detach()), "grad_u": float(g) * math.exp(u),
             "result": res, "on_limit": u <= lo + 1e-9 or u >= hi - 1e-9}
        evals.append(e)
        return e

    def stationary(e) -> bool:
        return abs(e["grad_u"]) <= STATIONARY_RTOL * abs(e["loss"])  # False for a NaN derivative

    def usable(e) -> bool:
        # a derivative that is not finite (an ill-conditioned solve far out on the scale axis)
        # ends the search at the evaluations made: it can neither bracket nor step
        return math.isfinite(e["grad_u"]) and math.isfinite(e["loss"])

    a = evaluate(math.log(init_scales[0]))
    budget = max(1, learned.scale_evaluations)
    b, step = None, math.log(2.0)
    while len(evals) < budget and usable(a) and not stationary(a):
        u = min(hi, max(lo, a["u"] - math.copysign(step, a["grad_u"])))
        if u == a["u"]:
            break  # at a documented limit
        c = evaluate(u)
        if not usable(c):
            break
        if math.copysign(1, c["grad_u"]) != math.copysign(1, a["grad_u"]):
            b = c
            break
        a, step = c, 2.0 * step  # the steps grow (s x2, x4, x16, ...): a bracket in few passes
    side = 0
    while b is not None and len(evals) < budget:
        # regula falsi on dL/du = 0 between a and b, with the Illinois halving against stagnation
        ga, gb = a["grad_u"], b["grad_u"]
        u = (a["u"] * gb - b["u"] * ga) / (gb - ga)
        if abs(u - a["u"]) < 0.02 or abs(u - b["u"]) < 0.02:
            break
        c = evaluate(u)
        if not usable(c) or stationary(c):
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
    # Without a bracket the search stopped on its budget while the derivative still pointed
    # outward: when the best evaluation is the outermost one, the optimum may lie beyond it, so
    # the value is reported as on an edge (like a limit), not as a choice.
    outer = max(evals, key=lambda e: -math.copysign(1, evals[0]["grad_u"]) * e["u"])
    best["unbracketed"] = b is None and not stationary(evals[-1]) and best is outer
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
    return best, history
