"""Tests for rgbdpose.regression.weighting.closed_form and learned_weights: F / M measures, centred alignment, learned weights."""

import math

import numpy as np
import pytest
import torch

from rgbdpose.regression import KernelRidge, angles_to_targets, targets_to_angles
from rgbdpose.regression.heldout.paths import kfold_groups
from rgbdpose.regression.heldout.schemes import LeaveGroupsOut, LeaveOneOut
from rgbdpose.regression.weighting.learned import LearnedWeights, learned_weights
from rgbdpose.regression.weighting.closed_form import CLOSED_FORM_WEIGHTS
from rgbdpose.regression.kernel_sum import WeightedKernelSum, combine_kernels
from rgbdpose.regression.weighting.closed_form import (
    average_weights,
    centered_alignment_weights,
    f_measure_weights,
    m_measure_weights,
)

D = torch.float64


pytestmark = pytest.mark.usefixtures("one_thread")  # tiny matrices: one thread (conftest.py)


def _three_by_three():
    """Poses 0°, 90°, 180°: V = [[1,0],[0,1],[-1,0]], and kernels I, 11ᵀ, VVᵀ."""
    V = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]], dtype=D)
    Y = V @ V.T  # [[1,0,-1],[0,1,0],[-1,0,1]]
    return V, [torch.eye(3, dtype=D), torch.ones(3, 3, dtype=D), Y.clone()]


def _rbf(A, B, s):
    return torch.exp(-torch.cdist(A, B) ** 2 / (2 * s * s))


# ------------------------------------------------------------------ closed-form weights


def test_f_measure_hand_computed_3x3():
    V, ks = _three_by_three()
    # by hand: ‖VVᵀ‖_F = √5; ⟨I,VVᵀ⟩ = 3, ‖I‖ = √3; ⟨11ᵀ,VVᵀ⟩ = 1, ‖11ᵀ‖ = 3; A(VVᵀ,VVᵀ) = 1
    a = np.array([3 / (math.sqrt(3) * math.sqrt(5)), 1 / (3 * math.sqrt(5)), 1.0])
    np.testing.assert_allclose(f_measure_weights(ks, V).numpy(), a / a.sum(), rtol=1e-12)


def test_m_measure_hand_computed_3x3():
    V, ks = _three_by_three()
    # leave-one-out MSE (mean over samples of ‖v − v̂‖²) with λ = 1, worked out by hand:
    #   I:    every held-out prediction is 0                        -> M = 1
    #   11ᵀ:  prediction = (sum of the other two targets) / (2 + λ) -> M = (17/9 + 1 + 17/9)/3 = 43/27
    #   VVᵀ:  predictions (1/2, 0), 0, (−1/2, 0)                    -> M = (1/4 + 1 + 1/4)/3 = 1/2
    M = np.array([1.0, 43 / 27, 0.5])
    eta = (M.sum() - M) / ((3 - 1) * M.sum())
    np.testing.assert_allclose(eta, [113 / 334, 81 / 334, 140 / 334], rtol=1e-12)
    for heldout in (LeaveGroupsOut(kfold_groups(3, 3)), LeaveOneOut(), LeaveGroupsOut([1, 2, 4])):
        w, mse = m_measure_weights(ks, V, alpha=1.0, heldout=heldout, return_mse=True)
        np.testing.assert_allclose(mse.numpy(), M, rtol=1e-12, err_msg=type(heldout).__name__)
        np.testing.assert_allclose(w.numpy(), eta, rtol=1e-12, err_msg=type(heldout).__name__)


def _np_heldout_mse(K, V, lam, groups):
    n = K.shape[0]
    err = np.zeros(n)
    for lab in np.unique(groups):
        te = np.nonzero(groups == lab)[0]
        tr = np.nonzero(groups != lab)[0]
        B = np.linalg.solve(K[np.ix_(tr, tr)] + lam * np.eye(len(tr)), V[tr])
        err[te] = ((V[te] - K[np.ix_(te, tr)] @ B) ** 2).sum(1)
    return err.mean()


def test_m_measure_grouped_and_kfold_match_numpy_refits():
    g = torch.Generator().manual_seed(0)
    V = angles_to_targets(torch.rand(24, generator=g, dtype=D) * 360)
    feats = [V + s * torch.randn(24, 2, generator=g, dtype=D) for s in (0.1, 0.5, 2.0)]
    ks = [_rbf(X, X, 1.0) for X in feats]
    groups = np.array([1, 4] * 12)
    w, mse = m_measure_weights(ks, V, alpha=0.1, heldout=LeaveGroupsOut(torch.tensor(groups)), return_mse=True)
    ref = np.array([_np_heldout_mse(k.numpy(), V.numpy(), 0.1, groups) for k in ks])
    np.testing.assert_allclose(mse.numpy(), ref, rtol=1e-10)
    np.testing.assert_allclose(w.numpy(), (ref.sum() - ref) / (2 * ref.sum()), rtol=1e-10)
    # K-fold: a seeded split, so reproducible per seed, and every fold is used once
    w5a = m_measure_weights(ks, V, alpha=0.1, heldout=LeaveGroupsOut(kfold_groups(24, 5, seed=3)))
    w5b = m_measure_weights(ks, V, alpha=0.1, heldout=LeaveGroupsOut(kfold_groups(24, 5, seed=3)))
    assert torch.equal(w5a, w5b)
    folds = kfold_groups(24, 5, seed=3).numpy()
    assert sorted(np.bincount(folds).tolist()) == [4, 5, 5, 5, 5]
    ref5 = np.array([_np_heldout_mse(k.numpy(), V.numpy(), 0.1, folds) for k in ks])
    np.testing.assert_allclose(w5a.numpy(), (ref5.sum() - ref5) / (2 * ref5.sum()), rtol=1e-10)


def test_centered_alignment_matches_numpy_and_clips_negatives():
    V, ks = _three_by_three()
    g = torch.Generator().manual_seed(1)
    X = torch.randn(3, 2, generator=g, dtype=D)
    ks = [ks[0], X @ X.T, -(V @ V.T)]  # the last is anti-aligned: centred alignment −1
    H = np.eye(3) - np.ones((3, 3)) / 3
    Yc = H @ (V.numpy() @ V.numpy().T) @ H

    def calign(K):
        Kc = H @ K @ H
        return (Kc * Yc).sum() / (np.linalg.norm(Kc) * np.linalg.norm(Yc))

    a = np.array([calign(k.numpy()) for k in ks])
    assert a[2] == pytest.approx(-1.0)
    expect = np.clip(a, 0, None) / np.clip(a, 0, None).sum()
    w = centered_alignment_weights(ks, V)
    np.testing.assert_allclose(w.numpy(), expect, rtol=1e-10, atol=1e-15)
    assert w[2] == 0.0


def test_all_nonpositive_alignment_gives_uniform_with_warning():
    V, _ = _three_by_three()
    anti = -(V @ V.T)
    with pytest.warns(RuntimeWarning, match="uniform"):
        w = centered_alignment_weights([anti, 2 * anti], V)
    np.testing.assert_allclose(w.numpy(), [0.5, 0.5])


def test_average_and_combine_and_module():
    V, ks = _three_by_three()
    np.testing.assert_allclose(average_weights(ks).numpy(), [1 / 3] * 3)
    eta = torch.tensor([0.2, 0.3, 0.5], dtype=D)
    np.testing.assert_allclose(
        combine_kernels(ks, eta).numpy(), sum(e * k.numpy() for e, k in zip(eta.tolist(), ks)), rtol=1e-14
    )
    # rectangular test-train kernels combine too
    rect = [k[:2] for k in ks]
    assert combine_kernels(rect, eta).shape == (2, 3)
    m = WeightedKernelSum(3, init_weights=eta).double()
    np.testing.assert_allclose(m.weights.detach().numpy(), eta.numpy(), rtol=1e-6)
    assert torch.allclose(m(ks), combine_kernels(ks, m.weights))
    m(ks).sum().backward()
    assert m.raw_weights.grad is not None and torch.isfinite(m.raw_weights.grad).all()
    np.testing.assert_allclose(WeightedKernelSum(4).weights.detach().numpy(), [0.25] * 4)


def test_shape_errors():
    V, ks = _three_by_three()
    bad = ks[:2] + [torch.eye(4, dtype=D)]
    m_measure = lambda ks, V: m_measure_weights(ks, V, heldout=LeaveOneOut())  # noqa: E731
    for fn in (f_measure_weights, centered_alignment_weights, m_measure, learned_weights):
        with pytest.raises(ValueError, match="share the shape"):
            fn(bad, V)
    with pytest.raises(ValueError, match=r"expected targets of shape \(3, 2\)"):
        f_measure_weights(ks, V[:2])
    with pytest.raises(ValueError, match=r"expected weights of shape \(3,\)"):
        combine_kernels(ks, torch.ones(2, dtype=D))
    with pytest.raises(TypeError, match="non-empty list"):
        average_weights([])


# ------------------------------------------------------------------ learned weights


def _noise_problem():
    """One informative kernel (RBF on noisy pose features) and one pure-noise kernel.

    Two interleaved "elevations" of 36 poses each as groups, and a separate test set.
    """
    g = torch.Generator().manual_seed(0)
    th = torch.cat([torch.arange(36, dtype=D) * 10.0, torch.arange(36, dtype=D) * 10.0 + 5.0])
    groups = torch.cat([torch.ones(36), 4 * torch.ones(36)]).long()
    th_te = torch.rand(36, generator=g, dtype=D) * 360
    Xi = angles_to_targets(th) + 0.1 * torch.randn(72, 2, generator=g, dtype=D)
    Xi_te = angles_to_targets(th_te) + 0.1 * torch.randn(36, 2, generator=g, dtype=D)
    Zn = torch.randn(72, 2, generator=g, dtype=D)
    Zn_te = torch.randn(36, 2, generator=g, dtype=D)
    train = [_rbf(Xi, Xi, 0.5), _rbf(Zn, Zn, 0.5)]
    test = [_rbf(Xi_te, Xi, 0.5), _rbf(Zn_te, Zn, 0.5)]
    return train, test, angles_to_targets(th), th_te, groups


def _mean_angular_error(Ktr, Kte, V, th_te, alpha=1e-2):
    pred = targets_to_angles(KernelRidge(alpha=alpha).fit(Ktr, V).predict(Kte))
    d = (pred - th_te).abs() % 360
    return torch.minimum(d, 360 - d).mean().item()


@pytest.mark.parametrize("objective", ["group", "loo"])
def test_learned_weights_ignore_noise_kernel(objective):
    train, test, V, th_te, groups = _noise_problem()
    res = learned_weights(train, V, heldout=LeaveGroupsOut(groups) if objective == "group" else LeaveOneOut())
    assert isinstance(res, LearnedWeights)
    assert res.weights.sum().item() == pytest.approx(1.0)
    assert res.weights[1].item() < 0.05, res.weights
    assert res.history["loss"][-1] < res.history["loss"][0]
    err_learned = _mean_angular_error(combine_kernels(train, res.weights), combine_kernels(test, res.weights), V, th_te)
    err_single = min(_mean_angular_error(train[i], test[i], V, th_te) for i in range(2))
    assert err_learned <= err_single + 1e-6, (err_learned, err_single)


def test_learned_weights_deterministic_and_history():
    train, _, V, _, groups = _noise_problem()
    a = learned_weights(train, V, heldout=LeaveGroupsOut(groups), steps=40, seed=7, init="random")
    b = learned_weights(train, V, heldout=LeaveGroupsOut(groups), steps=40, seed=7, init="random")
    c = learned_weights(train, V, heldout=LeaveGroupsOut(groups), steps=40, seed=8, init="random")
    assert torch.equal(a.weights, b.weights)
    assert a.history == b.history
    assert a.history["weights"][0] != c.history["weights"][0]
    assert len(a.history["loss"]) == len(a.history["weights"]) == len(a.history["alpha"]) == 41
    np.testing.assert_allclose(a.history["weights"][-1], a.weights.tolist())
    assert a.alpha == 1e-2 and set(a.history["alpha"]) == {1e-2}


def test_learned_alpha_is_positive_and_moves():
    train, _, V, _, groups = _noise_problem()
    res = learned_weights(train, V, heldout=LeaveGroupsOut(groups), steps=60, learn_alpha=True, alpha=1.0, lr=0.1)
    assert res.history["alpha"][0] == pytest.approx(1.0)
    assert all(a > 0 for a in res.history["alpha"])
    assert res.alpha < 0.9  # λ = 1 oversmooths this easy problem; the objective lowers it
    assert res.history["loss"][-1] < res.history["loss"][0]


def test_learned_init_from_closed_form():
    train, _, V, _, groups = _noise_problem()
    res = learned_weights(train, V, heldout=LeaveGroupsOut(groups), steps=0, init="f-measure")
    np.testing.assert_allclose(res.weights.numpy(), f_measure_weights(train, V).numpy(), rtol=1e-5)


def test_divergence_lowers_lr_then_raises(monkeypatch):
    import rgbdpose.regression.heldout.schemes as hmod  # where every learned value's held-out residual comes from

    train, _, V, _, _ = _noise_problem()
    real = hmod.loo_residuals
    calls = {"n": 0}

    def flaky(K, V_, a):  # one non-finite loss at the 4th evaluation
        calls["n"] += 1
        out = real(K, V_, a)
        return out * float("nan") if calls["n"] == 4 else out

    monkeypatch.setattr(hmod, "loo_residuals", flaky)
    res = learned_weights(train, V, steps=10, lr=0.05)
    assert res.history["lr"][:3] == [0.05] * 3 and res.history["lr"][-1] == pytest.approx(0.005)
    assert all(math.isfinite(x) for x in res.history["loss"])

    def broken(K, V_, a):  # non-finite from the 2nd evaluation on
        calls["n"] += 1
        out = real(K, V_, a)
        return out * float("nan") if calls["n"] > 1 else out

    calls["n"] = 0
    monkeypatch.setattr(hmod, "loo_residuals", broken)
    with pytest.raises(FloatingPointError, match="diverged"):
        learned_weights(train, V, steps=10, max_lr_drops=2)


# ------------------------------------------------------------------ starting points


def test_learned_init_names_start_from_their_weighting():
    V, ks = _three_by_three()
    groups = [1, 2, 4]
    assert {"average", "f-measure", "m-measure", "centered-alignment"} <= set(CLOSED_FORM_WEIGHTS)
    expect = {
        "average": average_weights(ks),
        "f-measure": f_measure_weights(ks, V),
        "centered-alignment": centered_alignment_weights(ks, V),
        # leave-one-group-out with one sample per group: the hand-computed weights above
        "m-measure": torch.tensor([113 / 334, 81 / 334, 140 / 334], dtype=D),
    }
    for name, w in expect.items():
        np.testing.assert_allclose(CLOSED_FORM_WEIGHTS[name](ks, V, 1.0, LeaveGroupsOut(groups)).numpy(), w.numpy(), rtol=1e-12)
    for name, weighting in CLOSED_FORM_WEIGHTS.items():  # every entry, also one added later
        res = learned_weights(ks, V, alpha=1.0, heldout=LeaveGroupsOut(groups), steps=0, init=name)
        w = weighting(ks, V, 1.0, LeaveGroupsOut(groups))
        np.testing.assert_allclose(res.weights.numpy(), w.numpy(), rtol=1e-5, atol=1e-5, err_msg=name)  # 0 starts at 1e-6
    with pytest.raises(ValueError, match="expected init"):
        learned_weights(ks, V, init="learned")


def test_lbfgs_inner_optimiser_reaches_a_stationary_point_below_adams_loss():
    """learn_hyperparameters(optimizer="lbfgs") ends where the gradient vanishes, at a held-out
    loss no higher than Adam's after as many steps, in fewer evaluations; its history ends at the
    returned parameters."""
    import math

    from rgbdpose.regression.weighting.learned import LearningOptions, heldout_loss, learn_hyperparameters

    train, _, V, _, groups = _noise_problem()

    def build(_scales):
        return train

    kw = dict(n_kernels=2, alpha=0.1, learn_alpha=True, learn_scales=False, steps=200, lr=0.05, loss="cosine")
    adam = learn_hyperparameters(build, V, LeaveGroupsOut(groups), LearningOptions(**kw))
    lb = learn_hyperparameters(build, V, LeaveGroupsOut(groups), LearningOptions(optimizer="lbfgs", **kw))
    assert lb.history["loss"][-1] <= adam.history["loss"][-1] + 1e-9
    assert len(lb.history["loss"]) < len(adam.history["loss"])
    # stationary: the gradient in (logits, log λ) at the returned values is ~0
    logits = torch.log(lb.weights.clone()).requires_grad_(True)
    la = torch.tensor(math.log(lb.alpha), dtype=torch.float64, requires_grad=True)
    K = torch.softmax(logits, 0)[0] * train[0] + torch.softmax(logits, 0)[1] * train[1]
    loss = heldout_loss(LeaveGroupsOut(groups).kernel_residuals(K, V, la.exp()), V, "cosine")
    g = torch.autograd.grad(loss, [logits, la])
    assert max(float(x.abs().max()) for x in g) < 1e-5
    assert float(loss.detach()) == pytest.approx(lb.history["loss"][-1], rel=1e-9)
    with pytest.raises(ValueError, match="optimizer"):
        LearningOptions(optimizer="sgd", **kw)
