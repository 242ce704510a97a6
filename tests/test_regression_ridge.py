"""Tests for rgbdpose.regression: circular targets, kernel ridge, MKR, held-out residuals."""

import io
import warnings

import numpy as np
import pytest
import torch
from sklearn.kernel_ridge import KernelRidge as SkKernelRidge

from rgbdpose.regression import (
    KernelRidge,
    MultiKernelRidge,
    RidgeSolveWarning,
    angles_to_targets,
    grouped_heldout_residuals,
    loo_residuals,
    ridge_solve,
    targets_to_angles,
)


def _psd(n, rank, seed, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(n, rank, generator=g, dtype=dtype)
    return X @ X.T / rank


def _rbf(A, B, s=1.0):
    return torch.exp(-torch.cdist(A, B) ** 2 / (2 * s * s))


def _np_krr_fit(K, V, lam):
    # independent reference: plain numpy solve of (K + λI) B = V
    return np.linalg.solve(K + lam * np.eye(K.shape[0]), V)


# ------------------------------------------------------------------ circular targets


def test_angles_targets_known_values_and_roundtrip():
    deg = torch.tensor([0.0, 90.0, 180.0, 270.0, 359.5, 725.0], dtype=torch.float64)
    V = angles_to_targets(deg)
    assert V.shape == (6, 2)
    np.testing.assert_allclose(V[:4].numpy(), [[1, 0], [0, 1], [-1, 0], [0, -1]], atol=1e-12)
    back = targets_to_angles(V)
    np.testing.assert_allclose(back.numpy(), [0.0, 90.0, 180.0, 270.0, 359.5, 5.0], atol=1e-9)
    # scale does not matter, only direction
    np.testing.assert_allclose(targets_to_angles(3.0 * V).numpy(), back.numpy(), atol=1e-9)


def test_targets_to_angles_range_is_half_open():
    # atan2 of a tiny negative y is a tiny negative angle; remainder would round it to 360.0
    V = torch.tensor([[1.0, -1e-300], [1.0, -1e-17], [-1.0, -0.0]], dtype=torch.float64)
    out = targets_to_angles(V)
    assert bool(((out >= 0) & (out < 360)).all()), out


def test_circular_bad_input():
    with pytest.raises(ValueError, match=r"expected deg of shape \(n,\)"):
        angles_to_targets(torch.zeros(2, 2))
    with pytest.raises(ValueError, match=r"expected V of shape \(n, 2\)"):
        targets_to_angles(torch.zeros(4, 3))
    with pytest.raises(ValueError, match="finite"):
        angles_to_targets([0.0, float("nan")])


# ------------------------------------------------------------------ kernel ridge vs sklearn


@pytest.mark.parametrize("alpha", [1e-3, 1e-1, 2.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_kernel_ridge_matches_sklearn(alpha, seed):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(30, 4, generator=g, dtype=torch.float64)
    Xt = torch.randn(7, 4, generator=g, dtype=torch.float64)
    K, Kt = _rbf(X, X), _rbf(Xt, X)
    V = angles_to_targets(torch.rand(30, generator=g, dtype=torch.float64) * 360)
    ours = KernelRidge(alpha=alpha).fit(K, V)
    ref = SkKernelRidge(kernel="precomputed", alpha=alpha).fit(K.numpy(), V.numpy())
    np.testing.assert_allclose(ours.dual_coef_.numpy(), ref.dual_coef_, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(ours.predict(Kt).numpy(), ref.predict(Kt.numpy()), rtol=1e-8, atol=1e-10)
    ang = targets_to_angles(ours.predict(Kt))
    pr = ref.predict(Kt.numpy())
    np.testing.assert_allclose(ang.numpy(), np.degrees(np.arctan2(pr[:, 1], pr[:, 0])) % 360, atol=1e-7)


def test_kernel_ridge_low_rank_psd_matches_sklearn():
    K = _psd(25, 5, seed=3)  # rank 5 of 25: only the ridge makes it invertible
    V = torch.randn(25, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    ours = KernelRidge(alpha=0.05).fit(K, V)
    ref = SkKernelRidge(kernel="precomputed", alpha=0.05).fit(K.numpy(), V.numpy())
    np.testing.assert_allclose(ours.dual_coef_.numpy(), ref.dual_coef_, rtol=1e-7, atol=1e-9)


def test_kernel_ridge_float64_default_casts_and_keeps_input():
    K = _psd(10, 10, seed=5).float()
    V = torch.randn(10, 2, generator=torch.Generator().manual_seed(6))
    K_before = K.clone()
    m = KernelRidge(alpha=0.1).fit(K, V)
    assert m.dual_coef_.dtype == torch.float64
    assert m.predict(K).dtype == torch.float64
    assert torch.equal(K, K_before), "fit must not mutate the caller's K"
    m32 = KernelRidge(alpha=0.1, dtype=torch.float32).fit(K, V)
    assert m32.dual_coef_.dtype == torch.float32
    np.testing.assert_allclose(m32.dual_coef_.numpy(), m.dual_coef_.numpy(), rtol=1e-3, atol=1e-4)


def test_kernel_ridge_recovers_poses_on_identity_kernel():
    deg = torch.tensor([10.0, 100.0, 200.0, 300.0], dtype=torch.float64)
    K = torch.eye(4, dtype=torch.float64)
    out = targets_to_angles(KernelRidge(alpha=1e-6).fit(K, angles_to_targets(deg)).predict(K))
    np.testing.assert_allclose(out.numpy(), deg.numpy(), atol=1e-6)


def test_kernel_ridge_1d_targets():
    K = _psd(8, 8, seed=7)
    y = torch.randn(8, generator=torch.Generator().manual_seed(8), dtype=torch.float64)
    m = KernelRidge(alpha=0.3).fit(K, y)
    ref = SkKernelRidge(kernel="precomputed", alpha=0.3).fit(K.numpy(), y.numpy())
    assert m.predict(K).shape == (8,)
    np.testing.assert_allclose(m.predict(K).numpy(), ref.predict(K.numpy()), rtol=1e-8)


def test_kernel_ridge_state_roundtrip():
    K = _psd(9, 9, seed=9)
    V = angles_to_targets(torch.arange(9, dtype=torch.float64) * 40)
    m = KernelRidge(alpha=0.2).fit(K, V)
    buf = io.BytesIO()
    torch.save(m.to_state(), buf)
    buf.seek(0)
    m2 = KernelRidge.from_state(torch.load(buf, weights_only=True))
    assert torch.equal(m2.predict(K), m.predict(K))
    with pytest.raises(ValueError, match="keys"):
        KernelRidge.from_state({"alpha": 1.0})


# ------------------------------------------------------------------ errors


def test_predict_before_fit_raises():
    from rgbdpose.errors import NotFittedError
    from rgbdpose.regression.ridge.nearest import NearestPose

    # one not-fitted error across the package (a RuntimeError, as before)
    with pytest.raises(NotFittedError, match="not fitted"):
        KernelRidge().predict(torch.eye(3, dtype=torch.float64))
    with pytest.raises(NotFittedError, match="not fitted"):
        MultiKernelRidge().predict([torch.eye(3, dtype=torch.float64)])
    with pytest.raises(NotFittedError, match="not fitted"):
        NearestPose().predict(torch.eye(3, dtype=torch.float64))


def test_mismatched_shapes_raise():
    K = _psd(6, 6, seed=10)
    V = torch.randn(6, 2, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"expected V of shape \(6, t\)"):
        KernelRidge().fit(K, V[:5])
    with pytest.raises(ValueError, match="square"):
        KernelRidge().fit(K[:, :5], V)
    m = KernelRidge().fit(K, V)
    with pytest.raises(ValueError, match=r"expected K_test_train of shape \(m, 6\), got \(2, 5\)"):
        m.predict(torch.zeros(2, 5, dtype=torch.float64))
    with pytest.raises(ValueError, match="share the shape"):
        MultiKernelRidge().fit([K, _psd(5, 5, seed=11)], V)
    mk = MultiKernelRidge().fit([K, K], V)
    with pytest.raises(ValueError, match="expected 2 test kernels"):
        mk.predict([K])
    with pytest.raises(ValueError, match=r"shape \(m, 6\)"):
        mk.predict([K[:, :4], K[:, :4]])


def test_bad_values_raise():
    K = _psd(4, 4, seed=12)
    V = torch.randn(4, 2, dtype=torch.float64)
    Kn = K.clone()
    Kn[0, 1] = float("nan")
    with pytest.raises(ValueError, match="finite"):
        KernelRidge().fit(Kn, V)
    with pytest.raises(ValueError, match="finite"):
        ridge_solve(K, V * float("inf"), 0.1)
    with pytest.raises(ValueError, match="alpha >= 0"):
        KernelRidge(alpha=-1.0).fit(K, V)
    with pytest.raises(TypeError, match="torch.Tensor"):
        KernelRidge().fit(K.numpy(), V)
    with pytest.raises(ValueError, match="alpha > 0"):
        loo_residuals(K, V, 0.0)


# ------------------------------------------------------------------ solver


def test_cholesky_fallback_warns_on_singular_kernel():
    K = torch.ones(4, 4, dtype=torch.float64)  # rank 1: Cholesky hits an exact zero pivot
    V = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 0.0]], dtype=torch.float64)
    K_before = K.clone()
    with pytest.warns(RidgeSolveWarning, match="falling back"):
        B = ridge_solve(K, V, 0.0)
    assert torch.equal(K, K_before)
    # the fallback is the minimum-norm least-squares solution
    np.testing.assert_allclose(B.numpy(), np.linalg.pinv(K.numpy()) @ V.numpy(), atol=1e-10)


def test_no_warning_on_well_posed_kernel():
    K = _psd(10, 10, seed=13)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        V = torch.ones(10, 1, dtype=torch.float64)
        B = ridge_solve(K, V, 1e-3)
    # no fallback was needed, and the solve is the ridge solution (K + λI) B = V
    torch.testing.assert_close((K + 1e-3 * torch.eye(10, dtype=torch.float64)) @ B, V, atol=1e-9, rtol=1e-9)


def test_ridge_solve_symmetrises_and_gradcheck():
    K = _psd(5, 5, seed=14)
    V = torch.randn(5, 2, generator=torch.Generator().manual_seed(15), dtype=torch.float64)
    Kasym = K + 1e-3 * torch.triu(torch.ones(5, 5, dtype=torch.float64), 1)
    B = ridge_solve(Kasym, V, 0.5)
    Ks = 0.5 * (Kasym + Kasym.T)
    np.testing.assert_allclose(B.numpy(), _np_krr_fit(Ks.numpy(), V.numpy(), 0.5), rtol=1e-10)
    Kg = K.clone().requires_grad_(True)
    a = torch.tensor(0.3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda k, al: ridge_solve(k, V, al), (Kg, a))


# ------------------------------------------------------------------ held-out residuals


def _explicit_refit_residuals(K, V, lam, test_sets):
    Kn, Vn = K.numpy(), V.numpy()
    n = Kn.shape[0]
    res = np.zeros_like(Vn)
    for test in test_sets:
        train = np.setdiff1d(np.arange(n), test)
        B = _np_krr_fit(Kn[np.ix_(train, train)], Vn[train], lam)
        res[test] = Vn[test] - Kn[np.ix_(test, train)] @ B
    return res


@pytest.mark.parametrize("lam", [1e-2, 0.5])
def test_loo_closed_form_equals_explicit_refits(lam):
    g = torch.Generator().manual_seed(16)
    X = torch.randn(15, 3, generator=g, dtype=torch.float64)
    K = _rbf(X, X, 1.5)
    V = angles_to_targets(torch.rand(15, generator=g, dtype=torch.float64) * 360)
    ours = loo_residuals(K, V, lam)
    ref = _explicit_refit_residuals(K, V, lam, [np.array([i]) for i in range(15)])
    np.testing.assert_allclose(ours.numpy(), ref, rtol=1e-8, atol=1e-11)
    # the textbook form (y − ŷ)/(1 − H_ii), H = K(K + λI)⁻¹, as a second independent check
    Kn = K.numpy()
    H = Kn @ np.linalg.inv(Kn + lam * np.eye(15))
    textbook = (V.numpy() - H @ V.numpy()) / (1 - np.diag(H))[:, None]
    np.testing.assert_allclose(ours.numpy(), textbook, rtol=1e-7, atol=1e-10)


def test_loo_residuals_gradcheck():
    K = _psd(6, 6, seed=17) + 0.1 * torch.eye(6, dtype=torch.float64)
    V = torch.randn(6, 2, generator=torch.Generator().manual_seed(18), dtype=torch.float64)
    Kg = K.clone().requires_grad_(True)
    a = torch.tensor(0.2, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda k, al: loo_residuals(k, V, al), (Kg, a))


def test_grouped_heldout_equals_explicit_refits():
    g = torch.Generator().manual_seed(19)
    X = torch.randn(18, 3, generator=g, dtype=torch.float64)
    K = _rbf(X, X, 1.0)
    V = angles_to_targets(torch.rand(18, generator=g, dtype=torch.float64) * 360)
    groups = torch.tensor([4, 1, 2] * 6)  # interleaved, unsorted labels
    ours = grouped_heldout_residuals(K, V, 0.05, groups)
    sets = [np.nonzero(groups.numpy() == lab)[0] for lab in (1, 2, 4)]
    np.testing.assert_allclose(ours.numpy(), _explicit_refit_residuals(K, V, 0.05, sets), rtol=1e-8, atol=1e-11)
    # with every sample its own group it is leave-one-out
    np.testing.assert_allclose(
        grouped_heldout_residuals(K, V, 0.05, list(range(18))).numpy(),
        loo_residuals(K, V, 0.05).numpy(),
        rtol=1e-8,
        atol=1e-11,
    )


def test_grouped_heldout_gradcheck_and_errors():
    K = _psd(6, 6, seed=20) + 0.1 * torch.eye(6, dtype=torch.float64)
    V = torch.randn(6, 2, generator=torch.Generator().manual_seed(21), dtype=torch.float64)
    Kg = K.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda k: grouped_heldout_residuals(k, V, 0.1, [1, 1, 1, 4, 4, 4]), (Kg,))
    with pytest.raises(ValueError, match="at least 2 distinct groups"):
        grouped_heldout_residuals(K, V, 0.1, [1] * 6)
    with pytest.raises(ValueError, match=r"expected groups of shape \(6,\)"):
        grouped_heldout_residuals(K, V, 0.1, [1, 4])


# ------------------------------------------------------------------ MKR


@pytest.mark.parametrize("alpha", [1e-2, 1.0])
def test_mkr_equals_stacked_least_squares(alpha):
    g = torch.Generator().manual_seed(22)
    Xa = torch.randn(20, 3, generator=g, dtype=torch.float64)
    Xb = torch.randn(20, 5, generator=g, dtype=torch.float64)
    Ta = torch.randn(6, 3, generator=g, dtype=torch.float64)
    Tb = torch.randn(6, 5, generator=g, dtype=torch.float64)
    K, G = _rbf(Xa, Xa), _rbf(Xb, Xb, 2.0)
    Kt, Gt = _rbf(Ta, Xa), _rbf(Tb, Xb, 2.0)
    V = angles_to_targets(torch.rand(20, generator=g, dtype=torch.float64) * 360)
    mkr = MultiKernelRidge(alpha=alpha).fit([K, G], V)
    # direct primal solution: min ‖[K|G] w − V‖² + λ‖w‖² as an augmented least-squares problem
    M = np.hstack([K.numpy(), G.numpy()])
    A = np.vstack([M, np.sqrt(alpha) * np.eye(40)])
    rhs = np.vstack([V.numpy(), np.zeros((40, 2))])
    w = np.linalg.lstsq(A, rhs, rcond=None)[0]
    b, c = mkr.dual_coef_
    np.testing.assert_allclose(b.numpy(), w[:20], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(c.numpy(), w[20:], rtol=1e-6, atol=1e-8)
    pred = np.hstack([Kt.numpy(), Gt.numpy()]) @ w
    np.testing.assert_allclose(mkr.predict([Kt, Gt]).numpy(), pred, rtol=1e-6, atol=1e-8)
    ang = targets_to_angles(mkr.predict([Kt, Gt])).numpy()
    np.testing.assert_allclose(ang, np.degrees(np.arctan2(pred[:, 1], pred[:, 0])) % 360, atol=1e-5)


def test_mkr_state_roundtrip_and_stacked_tensor_input():
    K, G = _psd(8, 8, seed=23), _psd(8, 3, seed=24)
    V = angles_to_targets(torch.arange(8, dtype=torch.float64) * 45)
    m = MultiKernelRidge(alpha=0.1).fit([K, G], V)
    m_stack = MultiKernelRidge(alpha=0.1).fit(torch.stack([K, G]), V)
    assert torch.allclose(m.predict([K, G]), m_stack.predict([K, G]))
    buf = io.BytesIO()
    torch.save(m.to_state(), buf)
    buf.seek(0)
    m2 = MultiKernelRidge.from_state(torch.load(buf, weights_only=True))
    assert torch.equal(m2.predict([K, G]), m.predict([K, G]))
