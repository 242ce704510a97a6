import numpy as np
import pytest

from rgbdpose.evaluation.metrics import angular_error, pose_accuracy, summarize


def test_angular_error_wraps_around():
    np.testing.assert_allclose(angular_error([350, 10, 180, 0], [10, 350, 0, 0]), [20, 20, 180, 0])
    np.testing.assert_allclose(angular_error([720.5], [0.5]), [0])


def test_symmetry_aware_error():
    # 2-fold: 180° apart is the same view; 0: everything is right
    np.testing.assert_allclose(angular_error([190, 100], [10, 10], symmetry=2), [0, 90])
    np.testing.assert_allclose(angular_error([190, 100], [10, 10], symmetry=0), [0, 0])
    np.testing.assert_allclose(angular_error([100, 100], [10, 10], symmetry=[4, 1]), [0, 90])


def test_accuracy_is_percent_of_half_turn():
    np.testing.assert_allclose(pose_accuracy([0, 90, 180], [0, 0, 0]), [100, 50, 0])


def test_summarize_against_hand_computation():
    pred = np.array([0, 90, 0, 180, 10])
    true = np.array([0, 0, 0, 0, 0])
    cats = ["a", "a", "b", "b", "b"]
    s = summarize(pred, true, cats, symmetry={"b": 2})
    acc = np.array([100, 50, 100, 0, 100 * (1 - 10 / 180)])
    assert s["median"] == pytest.approx(np.median(acc))
    assert s["mean"] == pytest.approx(acc.mean())
    means = [acc[:2].mean(), acc[2:].mean()]
    assert s["std_over_categories"] == pytest.approx(np.std(means))
    assert s["per_category"]["a"] == {"median": 75.0, "mean": 75.0, "n": 2}
    # with 2-fold symmetry on b the 180° error becomes 0
    acc_sym = acc.copy()
    acc_sym[3] = 100
    assert s["symmetry_aware"]["mean"] == pytest.approx(acc_sym.mean())


def test_bad_input():
    with pytest.raises(ValueError, match="same length"):
        angular_error([1, 2], [1])
    with pytest.raises(ValueError, match="non-finite"):
        angular_error([np.nan], [1])
    with pytest.raises(ValueError, match="no test predictions"):
        summarize([], [], [])


# -- paired bootstrap -------------------------------------------------------------------
from scipy import stats

from rgbdpose.evaluation.metrics import FUSED_METHODS, PredictionTable, compare_to_baseline, paired_bootstrap, read_predictions
from rgbdpose.regression.registry import LABELS


def _two_level_data(seed=0):
    rng = np.random.default_rng(seed)
    cats = np.repeat(["a", "b", "c", "d"], [30, 50, 20, 40])
    b = rng.uniform(40, 100, cats.size)
    a = b + rng.normal(1.0, 5.0, cats.size) + np.select([cats == "a", cats == "b"], [3.0, -2.0], 0.0)
    return a, b, cats


def test_bootstrap_constant_difference_is_a_point():
    a, b, cats = _two_level_data()
    r = paired_bootstrap(b + 2.5, b, cats, n_boot=500)
    assert r["diff"] == pytest.approx(2.5, abs=1e-12)
    assert r["low"] == pytest.approx(2.5, abs=1e-12) and r["high"] == pytest.approx(2.5, abs=1e-12)
    assert (r["n_boot"], r["n"], r["n_categories"], r["level"]) == (500, cats.size, 4, 0.95)


def test_bootstrap_identical_methods_give_exact_zero():
    a, _, cats = _two_level_data()
    r = paired_bootstrap(a, a.copy(), cats)
    assert r["diff"] == 0.0 and r["low"] == 0.0 and r["high"] == 0.0


def test_bootstrap_one_category_matches_scipy():
    rng = np.random.default_rng(3)
    b = rng.uniform(40, 100, 400)
    a = b + rng.normal(1.5, 6.0, b.size)
    ours = paired_bootstrap(a, b, ["x"] * b.size, n_boot=20000, seed=1)
    ref = stats.bootstrap((a, b), lambda x, y, axis=-1: np.mean(x - y, axis=axis), paired=True, vectorized=True,
                          n_resamples=20000, method="percentile", confidence_level=0.95,
                          random_state=np.random.default_rng(2)).confidence_interval
    assert ours["diff"] == pytest.approx(np.mean(a - b))
    width, ref_width = ours["high"] - ours["low"], ref.high - ref.low
    # two independent Monte-Carlo streams of 20000 replicates: widths agree within a few percent
    assert width == pytest.approx(ref_width, rel=0.05)
    assert ours["low"] == pytest.approx(ref.low, abs=0.05 * ref_width)
    assert ours["high"] == pytest.approx(ref.high, abs=0.05 * ref_width)
    # and no categories at all is the same one-level bootstrap, draw for draw
    assert paired_bootstrap(a, b, None, n_boot=20000, seed=1) == ours


def test_bootstrap_two_levels_widen_the_interval_by_the_category_spread():
    a, b, cats = _two_level_data()
    two = paired_bootstrap(a, b, cats, n_boot=4000, seed=0)
    one = paired_bootstrap(a, b, None, n_boot=4000, seed=0)
    assert two["diff"] == one["diff"] == pytest.approx(np.mean(a - b))
    assert two["low"] < two["diff"] < two["high"]
    # the category offsets (+3, -2, 0, 0) add between-category variance the image-only bootstrap misses
    assert two["high"] - two["low"] > 1.5 * (one["high"] - one["low"])


def test_bootstrap_two_level_spread_matches_its_variance_formula():
    # Equal-size categories: the replicate mean is the mean of C category means, each the mean
    # of a category drawn at random plus its own image-resampling noise, so
    # Var = (1/C)[Var_between(ddof=0) + mean_c(Var_within_c(ddof=0) / n)].
    rng = np.random.default_rng(5)
    n, C = 60, 8
    cats = np.repeat([f"c{i}" for i in range(C)], n)
    d = rng.normal(0, 4, C * n) + np.repeat(rng.normal(0, 3, C), n)
    r = paired_bootstrap(d, np.zeros_like(d), cats, n_boot=20000, seed=0)
    g = d.reshape(C, n)
    var = (g.mean(1).var() + (g.var(1) / n).mean()) / C
    expected = 2 * stats.norm.ppf(0.975) * np.sqrt(var)
    assert r["high"] - r["low"] == pytest.approx(expected, rel=0.06)


def test_bootstrap_seeded_and_checked():
    a, b, cats = _two_level_data()
    assert paired_bootstrap(a, b, cats, seed=7) == paired_bootstrap(a, b, cats, seed=7)
    assert paired_bootstrap(a, b, cats, seed=7) != paired_bootstrap(a, b, cats, seed=8)
    with pytest.raises(ValueError, match="acc_a and acc_b must have the same length"):
        paired_bootstrap(a, b[:-1], cats)
    with pytest.raises(ValueError, match="categories must have one entry per image"):
        paired_bootstrap(a, b, cats[:-1])
    with pytest.raises(ValueError, match="n_boot"):
        paired_bootstrap(a, b, cats, n_boot=0)
    with pytest.raises(ValueError, match="level"):
        paired_bootstrap(a, b, cats, level=95)
    with pytest.raises(ValueError, match="no images"):
        paired_bootstrap([], [], [])


def test_fused_methods_are_config_methods():
    # every method on both kernels except the nearest-pose baseline, the paper's three among them
    from rgbdpose.regression.registry import REGISTRY

    both = {m.key for m in REGISTRY if m.kernels == ("rgb", "depth") and m.regressor.name != "nearest-pose"}
    assert {"MKR", "MKL-F", "MKL-M"} <= set(FUSED_METHODS) == both <= set(LABELS)
    assert "gsGB" not in FUSED_METHODS and "dHOG" not in FUSED_METHODS


def _write_predictions(path, table):
    lines = ["path,category,instance,video,true_deg,method,pred_deg"]
    for m, pred in table.pred_deg.items():
        for p, c, t, q in zip(table.paths, table.categories, table.true_deg, pred):
            lines.append(f"{p},{c},{c}_1,2,{t:.3f},{m},{q:.3f}")
    path.write_text("\n".join(lines) + "\n")


def test_read_predictions_and_compare_to_baseline(tmp_path):
    rng = np.random.default_rng(0)
    n = 40
    cats = np.repeat(["mug", "cup"], n // 2)
    true = np.round(rng.uniform(0, 360, n), 3)
    preds = {k: np.round((true + rng.normal(0, s, n)) % 360, 3) for k, s in
             [("gsGB", 30), ("MKR", 20), ("MKL-F", 25), ("dHOG", 60)]}
    table = PredictionTable(np.array([f"/d/img{i}" for i in range(n)]), cats, true, preds)
    _write_predictions(tmp_path / "predictions.csv", table)
    back = read_predictions(tmp_path)
    np.testing.assert_array_equal(back.paths, table.paths)
    np.testing.assert_array_equal(back.categories, cats)
    np.testing.assert_allclose(back.true_deg, true)
    for k in preds:
        np.testing.assert_allclose(back.pred_deg[k], preds[k])
    res = compare_to_baseline(back, n_boot=300)
    assert list(res) == ["MKR", "MKL-F"]  # fused methods only, in FUSED_METHODS order
    for m in res:
        want = np.mean(pose_accuracy(preds[m], true) - pose_accuracy(preds["gsGB"], true))
        assert res[m]["diff"] == pytest.approx(want)
        assert res[m] == {**paired_bootstrap(back.accuracy(m), back.accuracy("gsGB"), cats, n_boot=300),
                          "baseline": "gsGB"}
    assert list(compare_to_baseline(back, baseline="dHOG", methods=["gsGB"], n_boot=50)) == ["gsGB"]
    with pytest.raises(KeyError, match="MKL-M"):
        compare_to_baseline(back, methods=["MKL-M"])
    with pytest.raises(ValueError, match="baseline itself"):
        compare_to_baseline(back, methods=["gsGB"])


def test_read_predictions_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="predictions.csv"):
        read_predictions(tmp_path)
    f = tmp_path / "predictions.csv"
    f.write_text("path,category,true_deg,method,pred_deg\n")
    with pytest.raises(ValueError, match="missing column.*instance"):
        read_predictions(f)
    head = "path,category,instance,video,true_deg,method,pred_deg\n"
    f.write_text(head + "a,mug,mug_1,2,10,gsGB,12\nb,mug,mug_1,2,20,gsGB,22\na,mug,mug_1,2,10,MKR,11\n")
    with pytest.raises(ValueError, match="MKR predicts 1 of the 2 images"):
        read_predictions(f)
    f.write_text(head + "a,mug,mug_1,2,10,gsGB,12\na,mug,mug_1,2,11,MKR,11\n")
    with pytest.raises(ValueError, match=r"predictions.csv:3: image a"):
        read_predictions(f)
    f.write_text(head + "a,mug,mug_1,2,ten,gsGB,12\n")
    with pytest.raises(ValueError, match="not numbers"):
        read_predictions(f)
    with pytest.raises(ValueError, match="pred_deg\\['x'\\] has 1 rows"):
        PredictionTable(np.array(["a", "b"]), np.array(["m", "m"]), np.zeros(2), {"x": np.zeros(1)})
