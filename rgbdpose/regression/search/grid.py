"""The grid search of a method's λ and bandwidth scales on held-out training data, bracketing its optimum.

Every (scales, λ) candidate's held-out error comes from the method's weighting at the held-out
kernels of its scales (:meth:`rgbdpose.regression.weighting.weightings.Weighting.candidate_errors`).
A grid axis whose best value is on its edge is widened (:func:`widen_axis`) up to documented hard
limits (:data:`SEARCH_LIMITS`); :func:`on_edge` tells what still ends there.
"""

from __future__ import annotations

import itertools

import torch

from rgbdpose.regression.search.result import SearchResult, SearchTask

__all__ = ["SEARCH_LIMITS", "widen_axis", "on_edge", "grid_search"]


#: Documented hard limits of a bracketing search: an axis is widened geometrically (λ by a
#: decade of its grid's spacing, a scale by a factor 2) while its best value sits on an edge, up
#: to these bounds. λ is relative to the mean diagonal of the regularised kernel.
SEARCH_LIMITS = {"alpha_rel": (1e-8, 1e4), "scale": (2.0**-6, 2.0**6)}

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


def _candidate_errors(task: SearchTask, heldout, r, d, rel, memo: dict) -> tuple[list, list]:
    """Held-out errors (degrees) and weights of one scale pair at every relative λ of ``rel``."""
    rel = torch.tensor(rel, dtype=torch.float64)
    return task.weighting.candidate_errors(heldout.at(r, d), task.V, rel, task.settings.alpha, memo=(r, d, memo),
                                           settings=task.settings)


def grid_search(task: SearchTask, kernels, heldout) -> SearchResult:
    """Every (scales, λ) candidate's held-out error and the best one; an axis whose best value is on
    its edge is widened (``SEARCH_LIMITS``) until the best is interior or the limit holds.

    Args:
        task: the method's :class:`SearchTask`.
        kernels: the category's :class:`rgbdpose.kernels.stage.ImageKernels` (its configured scale grid).
        heldout: the held-out data (:class:`rgbdpose.regression.heldout.schemes.LeaveOneOut` or
            :class:`rgbdpose.regression.heldout.fold_kernels.FoldKernels`); a widened visual axis
            adds its scales there.
    """
    s, uses = kernels.settings, task.uses
    rel = list(task.settings.alpha_grid)
    # the configured grid, not every scale the kernel stage holds: another method's search
    # (or a learned scale) may have added some, and one method's choice must not depend on
    # which methods ran before it
    r_axis = [float(x) for x in s.nodes("rgb")] if "rgb" in uses else [float(s.rgb_bandwidth_scale)]
    d_axis = [float(x) for x in s.nodes("depth")] if "depth" in uses else [float(s.depth_bandwidth_scale)]
    (a_lo, a_hi), (s_lo, s_hi) = SEARCH_LIMITS["alpha_rel"], SEARCH_LIMITS["scale"]
    step = (rel[-1] / rel[0]) ** (1.0 / (len(rel) - 1)) if len(rel) > 1 else 10.0
    seen: dict = {}  # (r, d, alpha_rel) -> (error, weights)
    memo: dict = {}  # what a weighting keeps across the candidates (MKL-M: single-kernel paths)
    for _ in range(64):
        for r, d in itertools.product(r_axis, d_axis):
            todo = [a for a in rel if (r, d, a) not in seen]
            if todo:
                err, ws = _candidate_errors(task, heldout, r, d, todo, memo)
                seen.update({(r, d, a): (e, w) for a, e, w in zip(todo, err, ws)})
        cands = [(r, d, a) for r, d in itertools.product(r_axis, d_axis) for a in rel]
        best = min(cands, key=lambda c: seen[c][0])  # the first of equals, in grid order
        if not task.settings.widen_at_edges:
            break
        grown = False
        wider = widen_axis(rel, best[2], a_lo, a_hi, step, 3)
        if wider is not None:
            rel, grown = wider, True
        if "rgb" in uses and s.set_kernel != "rff":
            wider = widen_axis(r_axis, best[0], s_lo, s_hi, 2.0, 1)
            if wider is not None:
                heldout.add_rgb_scales(wider)
                r_axis, grown = wider, True
        if "depth" in uses:
            wider = widen_axis(d_axis, best[1], s_lo, s_hi, 2.0, 1)
            if wider is not None:  # G is a closed form at any scale: nothing to precompute
                d_axis, grown = wider, True
        if not grown:
            break
    rows = [{"rgb_scale": r, "depth_scale": d, "alpha_rel": a, "heldout_error_deg": seen[(r, d, a)][0]}
            for r, d in itertools.product(r_axis, d_axis) for a in rel]
    edges = {"alpha": on_edge(rel, best[2]), "rgb_scale": "rgb" in uses and on_edge(r_axis, best[0]),
             "depth_scale": "depth" in uses and on_edge(d_axis, best[1])}
    w = seen[best][1]
    # the regressor makes λ absolute on its kernel
    return SearchResult(weights=None if w is None else w.detach().double().cpu(), alpha=None, alpha_rel=best[2],
                        rgb_scale=best[0], depth_scale=best[1], edges=edges, table=rows,
                        grid={"alpha_rel": rel, "rgb_scale": r_axis, "depth_scale": d_axis})
