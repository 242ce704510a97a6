import numpy as np
import pytest

from rgbdpose.metrics import angular_error, pose_accuracy, summarize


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
