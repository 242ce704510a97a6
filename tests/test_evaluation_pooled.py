"""The panel bootstrap and Holm's correction: known answers, and simulated panels whose truth is known."""

import numpy as np
import pytest

from rgbdpose.evaluation.metrics import paired_bootstrap
from rgbdpose.evaluation.pooled import bootstrap_p_value, holm, panel_bootstrap


def simulated_panel(rng, effect, renders=8, categories=6, images=30, tau=0.4, sigma_c=1.0, sigma=12.0):
    """Per-image differences = effect + render effect + category effect + image noise (a nested design)."""
    d, r, c = [], [], []
    for i in range(renders):
        u = rng.normal(0.0, tau)
        for j in range(categories):
            v = rng.normal(0.0, sigma_c)
            d.append(effect + u + v + rng.normal(0.0, sigma, images))
            r += [i] * images
            c += [f"cat{j}"] * images
    d = np.concatenate(d)
    base = rng.uniform(40, 90, d.size)  # the methods' accuracies: any baseline, the difference matters
    return base + d, base, np.array(r), np.array(c)


def test_constant_difference_gives_a_point_interval():
    a = np.array([3.0, 5.0, 4.0, 6.0, 7.0, 1.0])
    r = panel_bootstrap(a + 1.5, a, [1, 1, 2, 2, 3, 3], list("ababab"), n_boot=300)
    assert r["diff"] == pytest.approx(1.5)
    assert r["low"] == pytest.approx(1.5) and r["high"] == pytest.approx(1.5)
    assert r["p"] == 0.0 and r["n_renders"] == 3 and r["n_categories"] == 6


def test_replicate_variance_matches_the_unbiased_variance_of_the_pooled_mean():
    # Balanced panel: the replicates' variance is s_R²/R times the small-sample factor on τ² only,
    # so with no render effect beyond what categories and images bring it equals s_R²/R closely.
    rng = np.random.default_rng(3)
    a, b, r, c = simulated_panel(rng, 0.0, renders=6, tau=0.0)
    d = a - b
    means = np.array([d[r == i].mean() for i in range(6)])
    target = means.var(ddof=1) / 6
    res = panel_bootstrap(a, b, r, c, n_boot=4000, seed=1)
    width = (res["high"] - res["low"]) / (2 * 1.959964)
    # τ² is estimated near 0 here, so the interval's half-width is about 1.96 √(s_R²/R)
    assert width ** 2 == pytest.approx(target, rel=0.5)


def test_one_render_is_a_two_level_bootstrap_of_the_same_width():
    rng = np.random.default_rng(5)
    a, b, r, c = simulated_panel(rng, 1.0, renders=1, categories=8, images=40)
    pooled = panel_bootstrap(a, b, r, c, n_boot=3000, seed=2)
    two = paired_bootstrap(a, b, c, n_boot=3000, seed=2)
    assert pooled["diff"] == pytest.approx(two["diff"])
    # the plain two-level bootstrap counts the image noise twice; the matched one once: narrower or equal
    assert pooled["high"] - pooled["low"] <= (two["high"] - two["low"]) * 1.05


def _coverage(seed: int, effect: float, n: int = 200, **panel) -> float:
    """Share of ``n`` simulated panels whose 95 % interval holds the true ``effect``."""
    rng = np.random.default_rng(seed)
    covered = []
    for k in range(n):
        a, b, r, c = simulated_panel(rng, effect, **panel)
        res = panel_bootstrap(a, b, r, c, n_boot=400, seed=k)
        covered.append(res["low"] <= effect <= res["high"])
    return float(np.mean(covered))


def test_null_panels_cover_zero_about_95_percent():
    rate = _coverage(11, 0.0)
    assert 0.90 <= rate <= 0.99, rate


def test_null_panels_of_three_renders_cover_zero_about_95_percent():
    rng = np.random.default_rng(12)
    covered = [None] * 200
    for k in range(200):
        a, b, r, c = simulated_panel(rng, 0.0, renders=3)
        res = panel_bootstrap(a, b, r, c, n_boot=400, seed=k)
        covered[k] = res["low"] <= 0.0 <= res["high"]
    assert 0.90 <= float(np.mean(covered)) <= 0.99


def test_a_true_effect_is_found():
    rng = np.random.default_rng(13)
    found = 0
    for k in range(50):
        a, b, r, c = simulated_panel(rng, 1.5)
        res = panel_bootstrap(a, b, r, c, n_boot=400, seed=k)
        found += res["low"] > 0.0
    assert found >= 45  # power near 1 for an effect of 1.5 points at these variances


def test_holm_against_a_hand_computed_family():
    adj, sig = holm([0.001, 0.02, 0.04, 0.3])
    assert adj == pytest.approx([0.004, 0.06, 0.08, 0.3])
    assert sig == [True, False, False, False]
    adj, sig = holm([0.01, 0.011, 0.012])
    assert adj == pytest.approx([0.03, 0.03, 0.03]) and all(sig)
    assert holm([]) == ([], [])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        holm([0.5, 1.5])


def test_holm_against_statsmodels_definition():
    # Holm's adjusted p: max over j <= i of (m - j + 1) p_(j), capped at 1; checked on random families
    rng = np.random.default_rng(0)
    for _ in range(20):
        p = rng.uniform(0, 0.2, 7)
        adj, _ = holm(p)
        order = np.argsort(p)
        ref = np.empty(7)
        run = 0.0
        for i, idx in enumerate(order):
            run = max(run, min(1.0, (7 - i) * p[idx]))
            ref[idx] = run
        assert adj == pytest.approx(ref.tolist())


def test_p_value_agrees_with_the_interval():
    rng = np.random.default_rng(21)
    for k in range(30):
        a, b, r, c = simulated_panel(rng, rng.uniform(-1, 1), renders=4)
        res = panel_bootstrap(a, b, r, c, n_boot=1000, seed=k)
        excludes = res["low"] > 0 or res["high"] < 0
        assert excludes == (res["p"] < 0.05) or abs(res["p"] - 0.05) < 0.01
    assert bootstrap_p_value(np.array([1.0, 2.0, 3.0])) == 0.0


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="renders must have one entry per image"):
        panel_bootstrap([1.0, 2.0], [0.0, 0.0], [1], ["a", "a"])
    with pytest.raises(ValueError, match="non-finite"):
        panel_bootstrap([np.nan, 2.0], [0.0, 0.0], [1, 1], ["a", "a"])
    with pytest.raises(ValueError, match="n_boot"):
        panel_bootstrap([1.0], [0.0], [1], ["a"], n_boot=0)


def test_panels_with_a_true_effect_cover_it_about_95_percent():
    # coverage of a non-zero effect (0.945 measured): the interval is centred on the pooled mean
    rate = _coverage(21, 1.0)
    assert 0.90 <= rate <= 0.99, rate


def test_the_two_level_bootstrap_covers_a_category_level_effect_and_the_image_one_does_not():
    # report.compare's interval (paired_bootstrap over categories, then images): one render of 10
    # categories whose own effects vary (sd 2) around a true effect of 0.5, with image noise sd 6.
    # Resampling images alone ignores the category effects and must under-cover (0.67 measured);
    # the two-level interval covers 0.91 (the percentile interval's small-sample shortfall with 10
    # categories, as the panel bootstrap's with 3 renders).
    rng = np.random.default_rng(22)
    two, flat = [], []
    for k in range(200):
        a, b, _, c = simulated_panel(rng, 0.5, renders=1, categories=10, images=30, tau=0.0, sigma_c=2.0, sigma=6.0)
        res = paired_bootstrap(a, b, c, n_boot=400, seed=k)
        two.append(res["low"] <= 0.5 <= res["high"])
        res = paired_bootstrap(a, b, None, n_boot=400, seed=k)
        flat.append(res["low"] <= 0.5 <= res["high"])
    assert float(np.mean(two)) >= 0.88, np.mean(two)
    assert float(np.mean(flat)) <= 0.75, np.mean(flat)
