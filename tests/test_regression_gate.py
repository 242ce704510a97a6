"""mkl-gated: the permutation test of a kernel's yaw alignment, and the F-measure weights it gates."""

import numpy as np
import pytest
import scipy.stats
import torch

from rgbdpose.regression import angles_to_targets
from rgbdpose.regression.heldout.schemes import LeaveOneOutKernels
from rgbdpose.regression.registry import spec
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.regression.weighting.closed_form import f_measure_weights
from rgbdpose.regression.weighting.gate import gated_weights, harmonic_targets, permutation_alignment_test
from rgbdpose.regression.weighting.weightings import GatedWeighting


def _rbf(X, s=1.0):
    return torch.exp(-torch.cdist(X, X).square() / (2 * s * s))


def _poses(n=80, seed=0):
    g = torch.Generator().manual_seed(seed)
    deg = torch.rand(n, generator=g, dtype=torch.float64) * 360
    return deg, angles_to_targets(deg), g


def test_harmonic_targets_known_answer():
    V = angles_to_targets(torch.tensor([30.0, 100.0], dtype=torch.float64))
    want = angles_to_targets(torch.tensor([60.0, 200.0], dtype=torch.float64))
    torch.testing.assert_close(harmonic_targets(V, 2), want)
    torch.testing.assert_close(harmonic_targets(V, 1), V)


def test_the_test_tells_a_yaw_kernel_from_one_without_yaw():
    deg, V, g = _poses()
    yaw = _rbf(torch.cat([V, 0.3 * torch.randn(80, 2, generator=g, dtype=torch.float64)], 1))
    a, p = permutation_alignment_test(yaw, V, n_perm=199)
    assert float(p[0]) == pytest.approx(1 / 200) and float(a[0]) > 0.3
    noise = _rbf(torch.randn(80, 4, generator=g, dtype=torch.float64))
    _, p = permutation_alignment_test(noise, V, n_perm=199)
    assert float(p.min()) > 0.05
    # a kernel of the yaw modulo 180° (a two-fold symmetric shape's depth): the first harmonic
    # sees nothing, the second does
    half = _rbf(harmonic_targets(V, 2) + 0.1 * torch.randn(80, 2, generator=g, dtype=torch.float64))
    _, p = permutation_alignment_test(half, V, n_perm=199)
    assert float(p[0]) > 0.05 and float(p[1]) == pytest.approx(1 / 200)


def test_p_values_agree_with_scipy_permutation_test():
    # an independent reference: scipy's permutation test on the same statistic (the centred
    # alignment as a function of the label order), in a case where the p-value is not extreme
    deg, V, g = _poses(n=50, seed=3)
    K = _rbf(torch.cat([0.15 * V, torch.randn(50, 3, generator=g, dtype=torch.float64)], 1))
    Kc = K.numpy() - K.numpy().mean(0) - K.numpy().mean(1)[:, None] + K.numpy().mean()
    W = harmonic_targets(V, 1).numpy()

    def alignment(order):
        Wp = W[np.asarray(order, dtype=int)]
        T = Wp @ Wp.T
        Tc = T - T.mean(0) - T.mean(1)[:, None] + T.mean()
        return (Kc * Tc).sum() / (np.linalg.norm(Kc) * np.linalg.norm(Tc))

    ref = scipy.stats.permutation_test((np.arange(50),), alignment, permutation_type="pairings",
                                       n_resamples=3000, alternative="greater", random_state=1)
    a, p = permutation_alignment_test(K, V, n_perm=3000, harmonics=(1,))
    assert float(a[0]) == pytest.approx(ref.statistic, abs=1e-12)
    assert 0.05 < ref.pvalue < 0.95  # the case is not extreme
    assert float(p[0]) == pytest.approx(ref.pvalue, abs=0.03)  # Monte Carlo error ~0.009 each


def test_gated_weights_zero_the_kernel_that_fails():
    deg, V, g = _poses()
    K = _rbf(torch.cat([V, 0.3 * torch.randn(80, 2, generator=g, dtype=torch.float64)], 1))
    G = _rbf(torch.randn(80, 4, generator=g, dtype=torch.float64))
    base = f_measure_weights([K, G], V)
    assert float(base[1]) > 0.1  # the F-measure gives the yaw-free kernel weight
    w, info = gated_weights([K, G], V, base, n_perm=199)
    assert w.tolist() == [1.0, 0.0] and info["passed"] == [True, False]
    # both pass: the base weights unchanged
    G2 = _rbf(torch.cat([V, 1.0 * torch.randn(80, 2, generator=g, dtype=torch.float64)], 1))
    base2 = f_measure_weights([K, G2], V)
    w, info = gated_weights([K, G2], V, base2, n_perm=199)
    assert info["passed"] == [True, True] and torch.equal(w, base2)
    # none passes: nothing to choose between, the base weights
    w, info = gated_weights([G, G], V, torch.tensor([0.3, 0.7], dtype=torch.float64), n_perm=199)
    assert info["passed"] == [False, False] and w.tolist() == [0.3, 0.7]
    with pytest.raises(ValueError, match="level"):
        gated_weights([K, G], V, base, level=1.5)


def test_mkl_gated_row_reads_the_settings():
    deg, V, g = _poses()
    K = _rbf(torch.cat([V, 0.3 * torch.randn(80, 2, generator=g, dtype=torch.float64)], 1))
    G = _rbf(torch.cat([V, 6.0 * torch.randn(80, 2, generator=g, dtype=torch.float64)], 1), 6.0)  # weak yaw
    row = spec("mkl-gated")
    assert isinstance(row.weighting, GatedWeighting) and row.kernels == ("rgb", "depth")
    held = LeaveOneOutKernels(K, G)
    w, info = GatedWeighting().choose(held, V, 0.01, RegressionSettings(gate_permutations=999))
    p_depth = min(info["p"][1].tolist())
    assert float(info["p"][0].min()) == pytest.approx(1 / 1000) and 0.01 < p_depth < 0.5  # a weak depth kernel
    # the decision follows the level: passes at a level above twice its p-value, fails below
    loose = GatedWeighting().weights(held, V, 0.01, RegressionSettings(gate_permutations=999, gate_level=0.99))
    assert torch.equal(loose, f_measure_weights([K, G], V))
    strict = GatedWeighting().weights(held, V, 0.01, RegressionSettings(gate_permutations=999, gate_level=0.01))
    assert strict.tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match="gate_level"):
        RegressionSettings(gate_level=0.0)
    with pytest.raises(ValueError, match="gate_permutations"):
        RegressionSettings(gate_permutations=0)


def test_gated_learned_is_the_passing_kernel_alone_or_learned_mkl(synthetic_split, cosine):
    """mkl-gated-learned: with a dHOG that holds no yaw the gate leaves the visual kernel alone, weight exactly
    1, and the predictions are gsGB's; where both kernels carry the yaw it is mkl-learned, to the bit."""
    from dataclasses import replace

    from rgbdpose.embedding.category import CategoryEmbedding
    from rgbdpose.kernels.stage import ImageKernels
    from rgbdpose.regression.pose import PoseRegressor
    from rgbdpose.regression.settings import LearnedSettings

    train, test, emb = synthetic_split
    settings = RegressionSettings(tuning="fixed", learned=LearnedSettings(steps=5, scale_evaluations=2))
    kernels = ImageKernels(emb, train, cosine)
    both = {m: PoseRegressor(m, settings).fit(train, kernels) for m in ("mkl-learned", "mkl-gated-learned")}
    assert torch.equal(both["mkl-learned"].weights_, both["mkl-gated-learned"].weights_)
    assert 0.0 < float(both["mkl-learned"].weights_[1]) < 1.0
    assert np.array_equal(both["mkl-learned"].predict(test, kernels), both["mkl-gated-learned"].predict(test, kernels))

    g = torch.Generator().manual_seed(5)  # a dHOG of noise: the depth kernel holds no yaw
    noise = lambda fs: replace(fs, dhog=torch.rand(fs.dhog.shape, generator=g, dtype=fs.dhog.dtype))  # noqa: E731
    train_n, test_n = noise(train), noise(test)
    kernels_n = ImageKernels(CategoryEmbedding(emb.settings).fit(train_n), train_n, cosine)
    gated = PoseRegressor("mkl-gated-learned", settings).fit(train_n, kernels_n)
    rgb = PoseRegressor("gsgb", settings).fit(train_n, kernels_n)
    assert gated.weights_.tolist() == [1.0, 0.0] and gated.history_ is None
    assert np.array_equal(gated.predict(test_n, kernels_n), rgb.predict(test_n, kernels_n))
    assert float(PoseRegressor("mkl-learned", settings).fit(train_n, kernels_n).weights_[1]) > 0.0
