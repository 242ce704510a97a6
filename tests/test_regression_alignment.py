"""The MKL literature's weightings (rgbdpose.regression.weighting.alignment and their registry rows) against
independent references: MKLpy (centred alignment, CKA's alignf solution, PWMK's transform) and
scipy's non-negative least squares for the constrained alignf QP."""

import numpy as np
import pytest
import scipy.optimize
import torch

from rgbdpose.regression import angles_to_targets
from rgbdpose.regression.weighting.alignment import (HELDOUT_SCORED, alignf_weights, center_kernel, heldout_alignment_weights,
                                           nonneg_quadratic_min, one_se_choice, performance_weights)
from rgbdpose.regression.weighting.closed_form import CLOSED_FORM_WEIGHTS, centered_alignment_weights
from rgbdpose.regression.registry import spec
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.regression.heldout.schemes import FoldPairs, LeaveGroupsOut, LeaveOneOut, LeaveOneOutKernels
from rgbdpose.regression.heldout.paths import fold_path_predictions
from rgbdpose.regression.weighting.weightings import (ClosedFormWeighting, PerformanceWeighting, SelectWeighting,
                                            image_errors)

mklpy = pytest.importorskip("MKLpy")
from MKLpy.algorithms import CKA, PWMK  # noqa: E402
from MKLpy.metrics import alignment as mklpy_alignment  # noqa: E402
from MKLpy.preprocessing import kernel_centering  # noqa: E402


def _rbf(X, s=1.0):
    return torch.exp(-torch.cdist(X, X).square() / (2 * s * s))


def _pose_kernels(n=40, seed=0, noise=(0.2, 0.6)):
    """Two kernels of the pose targets, the first less noisy than the second."""
    g = torch.Generator().manual_seed(seed)
    V = angles_to_targets(torch.rand(n, generator=g, dtype=torch.float64) * 360)
    ks = [_rbf(torch.cat([V, s * torch.randn(n, 3, generator=g, dtype=torch.float64)], 1)) for s in noise]
    return ks, V


def test_centred_alignment_weights_match_mklpy():
    ks, V = _pose_kernels()
    Y = V @ V.T
    ref = torch.tensor([float(mklpy_alignment(kernel_centering(k), kernel_centering(Y))) for k in ks])
    ours = centered_alignment_weights(ks, V)
    np.testing.assert_allclose(ours.numpy(), (ref / ref.sum()).numpy(), rtol=0, atol=1e-6)


def test_alignf_matches_mklpy_cka_where_the_unconstrained_optimum_is_positive():
    # MKLpy's CKA is alignf without the v >= 0 constraint, on a binary target's ideal kernel y yᵀ;
    # where its solution is positive the two must agree (up to the normalisation: L2 there, sum here)
    g = torch.Generator().manual_seed(3)
    n = 50
    y = torch.where(torch.rand(n, generator=g) < 0.5, -1.0, 1.0).double()
    y[0] = 1.0
    ks = [_rbf(torch.cat([y[:, None], s * torch.randn(n, 2, generator=g, dtype=torch.float64)], 1))
          for s in (0.4, 0.8, 1.2)]
    ref = CKA().combine_kernels([k.clone() for k in ks], y.clone()).weights.double()
    assert bool((ref > 0).all()), ref  # the case this test is about
    V = torch.stack([y, torch.zeros_like(y)], 1)  # V Vᵀ = y yᵀ
    ours = alignf_weights(ks, V)
    np.testing.assert_allclose(ours.numpy(), (ref / ref.sum()).numpy(), rtol=0, atol=1e-6)


def test_alignf_constrained_case_matches_scipy_nnls():
    # a kernel anti-aligned with the targets makes the unconstrained solution negative there
    ks, V = _pose_kernels(n=36, seed=1, noise=(0.3, 0.9))
    anti = center_kernel(-(V @ V.T)) + 0.05 * ks[1]
    ks = [ks[0], ks[1], anti]
    C = torch.stack([center_kernel(k).reshape(-1) for k in ks])
    M, a = (C @ C.T).numpy(), (C @ (V @ V.T).reshape(-1)).numpy()
    assert (np.linalg.solve(M, a) < 0).any()
    # vᵀMv − 2aᵀv = ‖Lᵀv − L⁻¹a‖² − const with M = L Lᵀ: non-negative least squares
    L = np.linalg.cholesky(M)
    v_ref, _ = scipy.optimize.nnls(L.T, np.linalg.solve(L, a))
    ours = alignf_weights(ks, V)
    np.testing.assert_allclose(ours.numpy(), v_ref / v_ref.sum(), rtol=0, atol=1e-6)
    assert float(ours[2]) == 0.0


@pytest.mark.parametrize("seed", range(5))
def test_nonneg_quadratic_min_against_a_bounded_solver(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(4, 6))
    M, a = A @ A.T, rng.normal(size=4)
    ref = scipy.optimize.minimize(lambda v: v @ M @ v - 2 * a @ v, np.ones(4), jac=lambda v: 2 * M @ v - 2 * a,
                                  bounds=[(0, None)] * 4, method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12})
    ours = nonneg_quadratic_min(torch.tensor(M), torch.tensor(a)).numpy()
    np.testing.assert_allclose(ours, ref.x, atol=1e-5)
    assert (ours >= 0).all()


@pytest.mark.parametrize("delta", [0.0, 0.5, 1.0])
def test_performance_weights_are_mklpy_pwmk(delta):
    acc = torch.tensor([0.87, 0.52, 0.7], dtype=torch.float64)
    ref = PWMK(delta=delta)._transform(acc.clone())
    np.testing.assert_allclose(performance_weights(acc, delta).numpy(), (ref / ref.sum()).numpy(), atol=1e-12)
    if delta == 1.0:
        assert float(performance_weights(acc, delta)[1]) == 0.0


def test_performance_weights_check_their_arguments():
    with pytest.raises(ValueError, match="delta in \\[0, 1\\]"):
        performance_weights(torch.tensor([0.5, 0.6]), 1.5)
    with pytest.raises(ValueError, match="accuracy"):
        performance_weights(torch.tensor([float("nan"), 0.6]))


@pytest.mark.parametrize("name", HELDOUT_SCORED)
def test_one_square_block_gives_the_in_sample_weights(name):
    ks, V = _pose_kernels()
    want = CLOSED_FORM_WEIGHTS[name](ks, V, 0.01, LeaveOneOut())
    got = heldout_alignment_weights(name, [(ks, V @ V.T)])
    np.testing.assert_allclose(got.numpy(), want.numpy(), atol=1e-12)


def test_heldout_rows_weighting_reads_the_fold_blocks():
    # a second kernel that is informative in-sample (its diagonal block) and noise across the folds
    n = 40
    (K, _), V = _pose_kernels(n=n)
    videos = torch.tensor([1] * 20 + [4] * 20)
    g = torch.Generator().manual_seed(5)
    G = _rbf(torch.randn(n, 2, generator=g, dtype=torch.float64))
    same = (videos[:, None] == videos[None, :]).double()
    G = G * (1 - same) + (V @ V.T * 0.5 + 0.5) * same
    pairs = []
    for v in (1, 4):
        tr, ho = torch.nonzero(videos != v).squeeze(1), torch.nonzero(videos == v).squeeze(1)
        pairs.append((tr, ho, (K[tr][:, tr], G[tr][:, tr]), (K[ho][:, tr], G[ho][:, tr])))
    held = RegressionSettings(weight_rows="heldout")
    w_in = ClosedFormWeighting("centered-alignment").weights(FoldPairs(pairs, K, G), V, 0.01, settings=RegressionSettings())
    w_ho = ClosedFormWeighting("centered-alignment").weights(FoldPairs(pairs, K, G), V, 0.01, settings=held)
    assert float(w_in[1]) > 0.3 and float(w_ho[1]) < float(w_in[1]) - 0.2
    assert ClosedFormWeighting("alignf").reads_heldout(held) and not ClosedFormWeighting("average").reads_heldout(held)
    with pytest.raises(ValueError, match="weight_rows=heldout.*not loo"):
        ClosedFormWeighting("f-measure").weights(LeaveOneOutKernels(K, G), V, 0.01, settings=held)


def test_one_se_choice_known_answers():
    e = torch.tensor([[10.0, 12.0, 11.0, 13.0], [40.0, 50.0, 45.0, 48.0], [9.0, 11.0, 10.0, 12.0]])
    chosen, info = one_se_choice(e, fused=2, singles=[0, 1], margin=1.0)
    assert chosen == 2 and info["single"] == 0 and info["gain"] == pytest.approx(1.0) and info["se"] == 0.0
    noisy = torch.tensor([[10.0, 12.0, 11.0, 13.0], [40.0, 50.0, 45.0, 48.0], [8.0, 14.0, 9.0, 14.0]])
    d = noisy[0] - noisy[2]  # mean 0.25, se = std / 2
    assert one_se_choice(noisy, 2, [0, 1], 0.0)[0] == 2
    assert one_se_choice(noisy, 2, [0, 1], float(d.mean() / (d.std() / 2)) + 1e-9)[0] == 0
    # a negative margin keeps the fused kernel unless the single one is clearly better
    worse = torch.tensor([[10.0, 12.0, 11.0, 13.0], [40.0, 50.0, 45.0, 48.0], [10.5, 11.0, 12.5, 13.5]])
    d = worse[0] - worse[2]  # mean −0.375
    se = float(d.std() / 2)
    assert one_se_choice(worse, 2, [0, 1], 0.0)[0] == 0
    assert one_se_choice(worse, 2, [0, 1], -0.375 / se - 1e-9)[0] == 2
    assert one_se_choice(worse, 2, [0, 1], -0.375 / se + 1e-9)[0] == 0
    with pytest.raises(ValueError, match="margin"):
        one_se_choice(e, 2, [0, 1], float("nan"))
    with pytest.raises(ValueError, match="single_margin"):
        one_se_choice(e, 2, [0, 1], 0.0, single_margin=float("inf"))


def test_one_se_choice_single_kernel_step_has_its_own_margin():
    # depth (row 1) a little better than the visual kernel (row 0); the fusion (row 2) far worse
    e = torch.tensor([[10.0, 12.0, 11.0, 13.0], [9.5, 12.5, 10.0, 12.5], [30.0, 30.0, 30.0, 30.0]], dtype=torch.float64)
    d = e[0] - e[1]  # mean 0.375
    t = float(d.mean() / (d.std() / 2))  # the gain in standard errors
    assert one_se_choice(e, 2, [0, 1], 1.0, single_margin=0.0) == (1, pytest.approx(one_se_choice(e, 2, [0, 1], 1.0)[1]))
    assert one_se_choice(e, 2, [0, 1], 1.0, single_margin=t - 1e-9)[0] == 1
    assert one_se_choice(e, 2, [0, 1], 1.0, single_margin=t + 1e-9)[0] == 0
    # step 2 compares the fusion with the reference the first step kept, not with the best single
    f = torch.tensor([[10.0, 12.0, 11.0, 13.0], [9.5, 12.5, 10.0, 12.5], [9.9, 11.9, 10.9, 12.9]], dtype=torch.float64)
    chosen, info = one_se_choice(f, 2, [0, 1], 0.0, single_margin=10.0)
    assert chosen == 2 and info["single"] == 0 and info["gain"] == pytest.approx(0.1)
    assert one_se_choice(f, 2, [0, 1], 0.0, single_margin=0.0)[0] == 1  # depth's 11.125 beats 11.4


def _grouped_pairs(K, G, videos):
    pairs = []
    for v in videos.unique().tolist():
        tr, ho = torch.nonzero(videos != v).squeeze(1), torch.nonzero(videos == v).squeeze(1)
        pairs.append((tr, ho, (K[tr][:, tr], G[tr][:, tr]), (K[ho][:, tr], G[ho][:, tr])))
    return pairs


def test_image_errors_are_the_heldout_path_per_image():
    (K, G), V = _pose_kernels()
    videos = torch.tensor([1, 4] * 20)
    pairs = _grouped_pairs(K, G, videos)
    pred = fold_path_predictions([(tr, ho, kt[0], kh[0]) for tr, ho, kt, kh in pairs], V, [0.01])[0]
    want = torch.rad2deg(torch.atan2(pred[:, 1], pred[:, 0]) - torch.atan2(V[:, 1], V[:, 0])).remainder(360)
    want = torch.minimum(want, 360 - want)
    torch.testing.assert_close(image_errors(FoldPairs(pairs, K, G), V, 0.01, (1.0, 0.0)), want)


def test_select_gives_an_uninformative_kernel_weight_zero():
    n = 60
    g = torch.Generator().manual_seed(7)
    V = angles_to_targets(torch.rand(n, generator=g, dtype=torch.float64) * 360)
    K = _rbf(torch.cat([V, 0.3 * torch.randn(n, 2, generator=g, dtype=torch.float64)], 1))
    G = _rbf(torch.randn(n, 4, generator=g, dtype=torch.float64))  # carries no pose
    pairs = _grouped_pairs(K, G, torch.tensor([1, 4] * 30))
    w, info = SelectWeighting().choose(FoldPairs(pairs, K, G), V, 0.01, settings=RegressionSettings())
    assert w.tolist() == [1.0, 0.0] and info["single"] == 0
    assert info["mean_errors"][1] > 60 and info["fused_weights"][1] > 0.1  # F-measure gives G weight
    # the same rule picks the depth kernel when only it carries the pose
    w, _ = SelectWeighting().choose(FoldPairs(_grouped_pairs(G, K, torch.tensor([1, 4] * 30)), G, K), V, 0.01,
                                    settings=RegressionSettings())
    assert w.tolist() == [0.0, 1.0]
    # and the fused kernel where each kernel sees half of the pose (cos θ, sin θ): each alone
    # confuses θ with its mirror image, their sum does not
    K2 = _rbf(V[:, :1] + 0.05 * torch.randn(n, 1, generator=g, dtype=torch.float64), 0.3)
    G2 = _rbf(V[:, 1:] + 0.05 * torch.randn(n, 1, generator=g, dtype=torch.float64), 0.3)
    pairs2 = _grouped_pairs(K2, G2, torch.tensor([1, 4] * 30))
    w, info = SelectWeighting().choose(FoldPairs(pairs2, K2, G2), V, 0.01, settings=RegressionSettings(select_margin=0.0))
    assert info["gain"] > 0 and w.tolist() == info["fused_weights"]


def test_pwmk_weighting_reads_each_kernels_heldout_accuracy():
    (K, G), V = _pose_kernels(noise=(0.2, 1.5))
    pairs = _grouped_pairs(K, G, torch.tensor([1, 4] * 20))
    acc = torch.stack([1 - image_errors(FoldPairs(pairs, K, G), V, 0.01, w).mean() / 180 for w in ((1.0, 0.0), (0.0, 1.0))])
    for delta in (0.0, 1.0):
        got = PerformanceWeighting().weights(FoldPairs(pairs, K, G), V, 0.01, settings=RegressionSettings(pwmk_delta=delta))
        torch.testing.assert_close(got, performance_weights(acc, delta))
    assert float(acc[0]) > float(acc[1])


def test_registry_rows_of_the_new_weightings():
    assert spec("mkl-alignf").weighting == ClosedFormWeighting("alignf")
    assert isinstance(spec("mkl-pwmk").weighting, PerformanceWeighting)
    assert isinstance(spec("mkl-select").weighting, SelectWeighting) and spec("mkl-select").weighting.fused == "f-measure"
    for name in ("mkl-alignf", "mkl-pwmk", "mkl-select"):
        assert spec(name).kernels == ("rgb", "depth") and spec(name).sweep_marker


def test_settings_check_the_new_keys():
    with pytest.raises(ValueError, match="pwmk_delta"):
        RegressionSettings(pwmk_delta=2.0)
    with pytest.raises(ValueError, match="select_margin"):
        RegressionSettings(select_margin=float("inf"))
    assert RegressionSettings(select_margin=-1.0).select_margin == -1.0
    with pytest.raises(ValueError, match="weight_rows"):
        RegressionSettings(weight_rows="test")
