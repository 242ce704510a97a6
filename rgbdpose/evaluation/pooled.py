"""The paired bootstraps of method differences, and Holm's correction of a family of them.

:func:`paired_bootstrap` resamples one run's categories, then its images (two levels); the
pooled comparisons over a panel of renders resample renders too (:func:`panel_bootstrap`).

A *panel* is a set of runs that differ only in the rendered data (the render seed): the same
methods on renders that share no image. A difference between two methods, pooled over the
panel, varies at three levels: between renders (each render draws its own instances, colours,
noise and cameras), between categories within a render, and between test images within a
category. :func:`panel_bootstrap` resamples all three, nested (renders with replacement; within
each drawn render its categories with replacement; within each drawn category its images with
replacement), so the interval covers a new panel drawn from the same renderer, not only new
images of these renders. The pooled statistic is the mean per-image difference over all images
of the panel (each render weighs by its number of test images, which is the same for every render
of one variant).
Resampled naively, the lower levels' variance would be counted once more at each level above
them; each level's deviations are therefore scaled to contribute its own variance component once
(:func:`_level_scales`), which the simulated panels of tests/test_evaluation_pooled.py check:
a null effect's 95 % interval covers 0 in 90-99 % of panels.

The family of comparisons a protocol names is corrected by Holm's step-down method
(:func:`holm`), which keeps the family-wise error rate at ``fwer`` for any dependence between
the comparisons (Holm, "A simple sequentially rejective multiple test procedure", Scand. J.
Statist. 6, 1979). Each comparison's p-value is the two-sided bootstrap p-value of its percentile
interval: twice the smaller share of replicates on either side of 0, so the percentile interval
at ``level`` excludes 0 exactly when ``p < 1 − level`` (up to ties at 0).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


__all__ = ["check_paired", "paired_bootstrap", "panel_bootstrap", "bootstrap_p_value", "holm"]


def check_paired(acc_a, acc_b, n_boot: int, level: float, who: str) -> tuple[np.ndarray, np.ndarray]:
    """The two accuracy vectors of a paired bootstrap as float64 arrays, after checking them and its settings."""
    a = np.asarray(acc_a, dtype=np.float64).reshape(-1)
    b = np.asarray(acc_b, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"acc_a and acc_b must have the same length, got {a.size} and {b.size}")
    if a.size == 0:
        raise ValueError(f"{who} got no images")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError(f"{who} got non-finite accuracies")
    if int(n_boot) != n_boot or n_boot < 1:
        raise ValueError(f"n_boot must be a positive integer, got {n_boot!r}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    return a, b


def paired_bootstrap(
    acc_a,
    acc_b,
    categories: Sequence[str] | None = None,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> dict:
    """Paired two-level bootstrap of the mean per-image difference ``acc_a − acc_b``.

    One replicate draws as many categories as there are, with replacement; every drawn
    category (each draw independently) then draws as many of its images as it has, with
    replacement; the replicate's statistic is the mean difference over all drawn images, the
    same pooled mean as the observed one. The interval is the percentile interval of the
    replicates (``numpy.quantile``, linear interpolation, as ``scipy.stats.bootstrap``'s
    ``method="percentile"``). With one category (or ``categories=None``) it is the ordinary
    paired image bootstrap.

    Args:
        acc_a, acc_b: (N,) per-image accuracies of two methods on the same N test images.
        categories: (N,) category of each image, or None for one group.
        n_boot: number of replicates, >= 1.
        seed: seed of the numpy generator; the same seed gives the same interval.
        level: coverage of the interval, in (0, 1).

    Returns:
        ``{"diff": observed mean difference, "low": …, "high": …, "level": level,
        "n_boot": n_boot, "n": N, "n_categories": C}`` (plain floats and ints).

    Example:
        >>> r = paired_bootstrap([80.0, 90.0, 70.0], [78.0, 88.0, 68.0], ["a", "a", "b"])
        >>> round(r["diff"], 6), round(r["low"], 6), round(r["high"], 6)
        (2.0, 2.0, 2.0)
    """
    a, b = check_paired(acc_a, acc_b, n_boot, level, "paired_bootstrap")
    if categories is None:
        codes = np.zeros(a.size, dtype=np.int64)
    else:
        cats = np.asarray(list(categories))
        if cats.shape != a.shape:
            raise ValueError(f"categories must have one entry per image, got {cats.size} for {a.size} images")
        _, codes = np.unique(cats, return_inverse=True)
    d = a - b
    n_boot = int(n_boot)
    rng = np.random.default_rng(seed)
    groups = [d[codes == c] for c in range(int(codes.max()) + 1)]
    n_cat = len(groups)
    # Level 1: how often each category is drawn in each replicate, (B, C).
    draws = rng.integers(0, n_cat, size=(n_boot, n_cat))
    counts = np.zeros((n_boot, n_cat), dtype=np.int64)
    np.add.at(counts, (np.repeat(np.arange(n_boot), n_cat), draws.ravel()), 1)
    total = np.zeros(n_boot)
    size = counts @ np.array([g.size for g in groups], dtype=np.int64)
    # Level 2: every draw of category c is its own resample of c's images; all draws of c
    # across all replicates are made at once and their sums scattered to their replicates.
    for c, g in enumerate(groups):
        m = int(counts[:, c].sum())
        if m == 0:
            continue
        sums = g[rng.integers(0, g.size, size=(m, g.size))].sum(axis=1)
        np.add.at(total, np.repeat(np.arange(n_boot), counts[:, c]), sums)
    reps = total / size
    tail_p = (1.0 - level) / 2.0
    low, high = np.quantile(reps, [tail_p, 1.0 - tail_p])
    return {
        "diff": float(d.mean()),
        "low": float(low),
        "high": float(high),
        "level": float(level),
        "n_boot": n_boot,
        "n": int(d.size),
        "n_categories": n_cat,
    }


def _codes(labels, n: int, what: str) -> np.ndarray:
    arr = np.asarray(list(labels))
    if arr.shape != (n,):
        raise ValueError(f"{what} must have one entry per image, got {arr.size} for {n} images")
    return np.unique(arr, return_inverse=True)[1].reshape(-1)


def bootstrap_p_value(reps: np.ndarray) -> float:
    """Two-sided bootstrap p-value of "the statistic is 0": ``2 · min(P(rep ≤ 0), P(rep ≥ 0))``, at most 1.

    Example:
        >>> bootstrap_p_value(np.array([0.5, 1.0, 2.0, -0.1]))
        0.5
    """
    reps = np.asarray(reps, dtype=np.float64)
    if reps.size == 0:
        raise ValueError("bootstrap_p_value got no replicates")
    return float(min(1.0, 2.0 * min(np.mean(reps <= 0.0), np.mean(reps >= 0.0))))


def _level_scales(dev_r: np.ndarray, dev_g: np.ndarray, resid: np.ndarray, n_renders: int, n_groups: int,
                  n: int, level: float) -> tuple[float, float, float]:
    """Scales of the render, category and image deviations that make each level count once.

    Resampling all three levels of raw data counts the lower levels' variance again at every
    level above them (a render's mean already holds its categories' and images' noise), which
    makes the interval too wide where images and categories dominate. Following the adjusted
    multi-stage bootstrap of Davison & Hinkley (Bootstrap Methods and their Application, 1997,
    §3.8), each level resamples its own deviations scaled so that its share of the bootstrap
    variance is its own variance component, estimated by the nested-ANOVA method of moments:

        s_I² = Σ resid² / (N − G),  s_C² = Σ dev_g² / (G − R),  s_R² = Σ dev_r² / (R − 1)
        σ_C² = max(0, s_C² − s_I² / n̄),  τ² = max(0, s_R² − s_C² / C̄)      (n̄ = N/G, C̄ = G/R)

    and the scales k² = component / (the level's plain bootstrap variance). Without truncation
    the replicates' variance is then s_R² / R, the unbiased variance of the pooled mean of a
    balanced panel (before the small-sample factor on τ² below). A level with one unit (one render; one category per render) has no
    variance of its own to estimate and is not resampled.
    """
    s_i2 = float(resid @ resid) / (n - n_groups) if n > n_groups else 0.0
    n_bar, c_bar = n / n_groups, n_groups / n_renders
    if n_groups > n_renders:
        s_c2 = float(dev_g @ dev_g) / (n_groups - n_renders)
        sigma_c2 = max(0.0, s_c2 - s_i2 / n_bar)
        below_r = s_c2 / c_bar
    else:
        sigma_c2, below_r = 0.0, s_i2 / (n_bar * c_bar)
    tau2 = max(0.0, float(dev_r @ dev_r) / (n_renders - 1) - below_r) if n_renders > 1 else 0.0

    def scale(component: float, devs: np.ndarray) -> float:
        plain = float(devs @ devs) / devs.size
        return float(np.sqrt(component / plain)) if plain > 0 else 0.0

    # τ² comes from R renders only: widen its share by (t_{R-1} / z)², so that an interval made of
    # the render level alone has Student's t coverage rather than the normal's (a small-sample
    # correction of ours; at 95 %, with 8 renders t/z = 1.20, with 3 renders 2.19).
    q = (1.0 + level) / 2.0
    if n_renders > 1:
        from scipy.stats import norm as normal, t as student_t  # here: scipy.stats takes ~2 s to import

        tau2 *= (student_t.ppf(q, n_renders - 1) / normal.ppf(q)) ** 2
    return scale(tau2, dev_r), scale(sigma_c2, dev_g), scale(s_i2, resid)


def panel_bootstrap(acc_a, acc_b, renders: Sequence, categories: Sequence, n_boot: int = 2000, seed: int = 0,
                    level: float = 0.95) -> dict:
    """Paired three-level bootstrap of the pooled mean difference ``acc_a − acc_b`` over a panel.

    Args:
        acc_a, acc_b: (N,) per-image accuracies of two methods on the same N test images, all
            renders of the panel together.
        renders: (N,) the render of each image (any hashable label, e.g. the render seed).
        categories: (N,) the category of each image; a category is resampled within its render.
        n_boot: replicates, >= 1.
        seed: seed of the numpy generator.
        level: coverage of the percentile interval, in (0, 1).

    Returns:
        ``{"diff", "low", "high", "p", "level", "n_boot", "n", "n_renders", "n_categories"}``:
        the observed pooled mean difference, its percentile interval, the two-sided bootstrap
        p-value (:func:`bootstrap_p_value`), and the counts (``n_categories`` counts
        (render, category) groups).

    Example:
        >>> r = panel_bootstrap([3.0, 5.0, 4.0, 6.0], [1.0, 3.0, 2.0, 4.0], [1, 1, 2, 2], ["a", "b", "a", "b"])
        >>> r["diff"], r["low"], r["high"], r["p"]
        (2.0, 2.0, 2.0, 0.0)
    """
    a, b = check_paired(acc_a, acc_b, n_boot, level, "panel_bootstrap")
    n_boot = int(n_boot)
    r_code = _codes(renders, a.size, "renders")
    c_code = _codes(categories, a.size, "categories")
    d = a - b
    # The (render, category) groups: group g belongs to render owner[g].
    pair = r_code * (int(c_code.max()) + 1) + c_code
    g_code = np.unique(pair, return_inverse=True)[1].reshape(-1)
    n_groups = int(g_code.max()) + 1
    owner = np.zeros(n_groups, dtype=np.int64)
    owner[g_code] = r_code
    n_renders = int(r_code.max()) + 1
    groups_of = [np.flatnonzero(owner == r) for r in range(n_renders)]
    sizes = np.bincount(g_code, minlength=n_groups)
    # The observed deviations at each level (image-weighted means).
    grand = float(d.mean())
    g_mean = np.bincount(g_code, weights=d, minlength=n_groups) / sizes
    r_mean = np.bincount(r_code, weights=d, minlength=n_renders) / np.bincount(r_code, minlength=n_renders)
    dev_r = r_mean - grand                       # render effects
    dev_g = g_mean - r_mean[owner]               # category effects within their render
    resid = d - g_mean[g_code]                   # image residuals within their category
    k_r, k_g, k_i = _level_scales(dev_r, dev_g, resid, n_renders, n_groups, d.size, level)
    # A group drawn in a replicate brings n_g images at its render's and its own (scaled) effect.
    shift = grand + k_r * dev_r[owner] + k_g * dev_g
    resid_of = [resid[g_code == g] for g in range(n_groups)]
    rng = np.random.default_rng(seed)
    # Level 1: the renders of each replicate, (B, R).
    r_draw = rng.integers(0, n_renders, size=(n_boot, n_renders))
    counts = np.zeros((n_boot, n_groups), dtype=np.int64)
    for r in range(n_renders):
        rep, _ = np.nonzero(r_draw == r)  # one row per drawn slot of render r: its replicate
        if rep.size == 0:
            continue
        gs = groups_of[r]
        # Level 2: each drawn slot draws as many of the render's categories as it has.
        pick = gs[rng.integers(0, gs.size, size=(rep.size, gs.size))]
        np.add.at(counts, (np.repeat(rep, gs.size), pick.ravel()), 1)
    total = counts @ (sizes * shift)
    # Level 3: every draw of a group resamples its images' residuals; all draws of a group at once.
    for g in range(n_groups):
        m = int(counts[:, g].sum())
        if m == 0 or k_i == 0.0:
            continue
        x = resid_of[g]
        sums = x[rng.integers(0, x.size, size=(m, x.size))].sum(axis=1)
        np.add.at(total, np.repeat(np.arange(n_boot), counts[:, g]), k_i * sums)
    reps = total / (counts @ sizes)
    tail_p = (1.0 - level) / 2.0
    low, high = np.quantile(reps, [tail_p, 1.0 - tail_p])
    return {"diff": grand, "low": float(low), "high": float(high), "p": bootstrap_p_value(reps),
            "level": float(level), "n_boot": n_boot, "n": int(d.size), "n_renders": n_renders,
            "n_categories": n_groups}


def holm(p_values: Sequence[float], fwer: float = 0.05) -> tuple[list[float], list[bool]]:
    """Holm's step-down correction of a family of p-values.

    The i-th smallest p-value (1-based) is multiplied by ``m − i + 1``, the products are made
    non-decreasing in that order and capped at 1; a comparison is significant where its adjusted
    p-value is below ``fwer``, the family-wise error rate.

    Returns:
        (adjusted p-values in the input order, significant flags in the input order).

    Example:
        >>> adj, sig = holm([0.01, 0.04, 0.03])
        >>> [round(x, 6) for x in adj], sig
        ([0.03, 0.06, 0.06], [True, False, False])
    """
    p = np.asarray(p_values, dtype=np.float64).reshape(-1)
    if p.size == 0:
        return [], []
    if not (np.isfinite(p).all() and (p >= 0).all() and (p <= 1).all()):
        raise ValueError(f"p-values must lie in [0, 1], got {p.tolist()}")
    order = np.argsort(p, kind="stable")
    m = p.size
    adj_sorted = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * p[order]))
    adj = np.empty(m)
    adj[order] = adj_sorted
    return [float(x) for x in adj], [bool(x < fwer) for x in adj]
