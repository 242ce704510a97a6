"""The strategies a registry row carries: each weighting, search and regressor against the functions
and estimators it stands for."""

import pytest
import torch

from rgbdpose.regression.registry import REGISTRY, spec
from rgbdpose.regression import KernelRidge, MultiKernelRidge, NearestPose, angles_to_targets
from rgbdpose.regression.heldout.schemes import FoldPairs, LeaveGroupsOut, LeaveOneOut, LeaveOneOutKernels
from rgbdpose.regression.heldout.paths import loo_path_predictions
from rgbdpose.regression.kernel_sum import combine_kernels
from rgbdpose.regression.ridge.fits import KernelRidgeFit, MultiKernelRidgeFit, NearestPoseFit
from rgbdpose.regression.weighting.closed_form import CLOSED_FORM_WEIGHTS, m_measure_weights
from rgbdpose.regression.heldout.paths import path_angular_error
from rgbdpose.regression.weighting.weightings import (ClosedFormWeighting, FixedWeighting, JointWeighting, MMeasureWeighting,
                                            Weighting)


def _kernels(n=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    th = torch.rand(n, generator=g, dtype=torch.float64) * 360
    V = angles_to_targets(th)
    feats = [torch.cat([V, 0.3 * torch.randn(n, d, generator=g, dtype=torch.float64)], 1) for d in (3, 6)]
    K, G = (torch.exp(-torch.cdist(f, f).square()) for f in feats)
    return K, G, V


def test_registry_rows_hold_strategy_objects():
    for m in REGISTRY:
        assert isinstance(m.weighting, Weighting), m.name
        if m.kernels:
            assert m.search is not None and m.regressor.model is not None, m.name
    assert spec("mkr").weighting.name == "joint" and isinstance(spec("mkr").regressor, MultiKernelRidgeFit)
    assert [m.key for m in REGISTRY if m.baseline] == ["gsGB"]


@pytest.mark.parametrize("name", ["f-measure", "average", "centered-alignment"])
def test_closed_form_weighting_is_its_function(name):
    K, G, V = _kernels()
    want = CLOSED_FORM_WEIGHTS[name]([K, G], V, 0.01, LeaveOneOut())
    torch.testing.assert_close(ClosedFormWeighting(name).weights(LeaveOneOutKernels(K, G), V, 0.01), want)


def test_fixed_joint_and_m_measure_weights():
    K, G, V = _kernels()
    assert FixedWeighting((1.0, 0.0)).weights(LeaveOneOutKernels(K, G), V, 0.01).tolist() == [1.0, 0.0]
    assert JointWeighting().weights(LeaveOneOutKernels(K, G), V, 0.01) is None
    # leave-one-out M-measure at the configured λ, as the weight function computes it
    torch.testing.assert_close(MMeasureWeighting().weights(LeaveOneOutKernels(K, G), V, 0.01),
                               m_measure_weights([K, G], V, alpha=0.01, heldout=LeaveOneOut()), rtol=1e-6, atol=1e-8)


def test_candidate_errors_of_fixed_weights_are_the_combined_path():
    K, G, V = _kernels()
    rel = torch.tensor([1e-3, 1e-1])
    err, ws = FixedWeighting((0.5, 0.5)).candidate_errors(LeaveOneOutKernels(K, G), V, rel, 0.01)
    Kc = combine_kernels([K, G], torch.tensor([0.5, 0.5], dtype=torch.float64))
    pred = loo_path_predictions(Kc, V, rel * float(torch.diagonal(Kc).mean()))
    assert len(err) == len(ws) == 2 and err[0] != err[1]
    # the errors are the mean angular errors of that path's leave-one-out predictions, at the weights
    torch.testing.assert_close(torch.tensor(err, dtype=torch.float64), path_angular_error(pred, V))
    assert all(w.tolist() == [0.5, 0.5] for w in ws)


def test_regressor_fits_are_their_estimators():
    K, G, V = _kernels()
    w = torch.tensor([0.3, 0.7], dtype=torch.float64)
    model, alpha = KernelRidgeFit().fit(K, G, V, w, 0.05, None)
    torch.testing.assert_close(model.predict(combine_kernels([K, G], w)),
                               KernelRidge(alpha=0.05).fit(combine_kernels([K, G], w), V).predict(combine_kernels([K, G], w)))
    assert alpha == 0.05
    _, rel_alpha = KernelRidgeFit().fit(K, G, V, w, None, 0.1)  # relative λ: times the mean diagonal
    assert rel_alpha == pytest.approx(0.1 * float(torch.diagonal(combine_kernels([K, G], w)).mean()))
    mkr, _ = MultiKernelRidgeFit().fit(K, G, V, None, 0.05, None)
    torch.testing.assert_close(MultiKernelRidgeFit().predict(mkr, K, G, None),
                               MultiKernelRidge(alpha=0.05).fit([K, G], V).predict([K, G]))
    nn, _ = NearestPoseFit().fit(K, G, V, w, 0.05, None)
    assert isinstance(nn, NearestPose)
    torch.testing.assert_close(NearestPoseFit().predict(nn, K, G, w), V)  # a training image's own pose


# ------------------------------------------------------------------ the end-to-end searches (#23)
def _fit_pair(synthetic_split, cosine, method: str, steps: int):
    """Fitted ``mkl-learned`` and ``method`` (``steps`` Adam steps) on the synthetic split, shared folds."""
    from rgbdpose.kernels.stage import ImageKernels
    from rgbdpose.regression.pose import PoseRegressor
    from rgbdpose.regression.settings import GuardSettings, LearnedSettings, RegressionSettings

    train, test, emb = synthetic_split
    kernels = ImageKernels(emb, train, cosine)
    guard = GuardSettings(steps=steps, patience=5)
    settings = RegressionSettings(learned=LearnedSettings(steps=15, scale_evaluations=2, learn_alpha=True, learn_bandwidths=True), ard=guard, depth_e2e=guard)
    regs = {m: PoseRegressor(m, settings).fit(train, kernels) for m in ("mkl-learned", method)}
    return regs, kernels, train, test


def test_ard_at_zero_steps_is_mkl_learned(synthetic_split, cosine):
    import numpy as np

    regs, kernels, _, test = _fit_pair(synthetic_split, cosine, method="mkl-ard", steps=0)
    base, ard = regs["mkl-learned"], regs["mkl-ard"]
    # step 0 is the start through ARD's parametrisation (softmax(log η), exp(log λ)): equal to rounding
    assert ard.weights_.tolist() == pytest.approx(base.weights_.tolist(), rel=1e-12)
    assert ard.alpha_ == pytest.approx(base.alpha_, rel=1e-12)
    h = ard.hyperparameters()["learned"]
    assert h["steps_taken"] == 0 and h["start"]["rgb_scale"] == base.rgb_scale_
    assert ard.history_["start"]["loss"] == base.history_["loss"]  # the mkl-learned run it started from
    # the ARD kernels at equal log-scales are the stage's (float32 coordinates: rounding only)
    d = np.abs((ard.predict(test, kernels) - base.predict(test, kernels) + 180) % 360 - 180)
    assert d.max() < 1e-3


def _sklearn_ridge_predictions(reg, kernels, train, K, G, Kt, Gt):
    """Poses in degrees of scikit-learn's ridge on ``reg``'s weights and λ over the kernels given."""
    import numpy as np
    from sklearn.kernel_ridge import KernelRidge as SkKernelRidge

    from rgbdpose.regression import angles_to_targets, targets_to_angles

    w = reg.weights_.double()
    kr = SkKernelRidge(alpha=reg.alpha_, kernel="precomputed").fit(
        (w[0] * K.double() + w[1] * G.double()).cpu().numpy(), angles_to_targets(train.poses.double()).numpy())
    return targets_to_angles(torch.from_numpy(kr.predict((w[0] * Kt.double() + w[1] * Gt.double()).cpu().numpy()))).numpy()


def test_ard_search_predicts_from_its_learned_scales_and_its_state_round_trips(synthetic_split, cosine, tmp_path):
    import numpy as np

    from rgbdpose.regression.weighting.ard import ard_kernels, coordinates_of, query_coordinates_of
    from rgbdpose.regression.pose import PoseRegressor

    regs, kernels, train, test = _fit_pair(synthetic_split, cosine, method="mkl-ard", steps=3)
    ard = regs["mkl-ard"]
    h = ard.hyperparameters()["learned"]
    assert h["steps_taken"] == 3 and len(ard.history_["objective"]) == 4
    assert len(ard.learned_["rgb_log_scales"]) == kernels.visual_coordinates.shape[-1]
    # the prediction is a ridge on the ARD kernels at the learned per-dimension scales
    u, w = ard.learned_["rgb_log_scales"], ard.learned_["depth_log_scales"]
    with torch.no_grad():
        K, G = ard_kernels(coordinates_of(kernels), u, w, None, "cosine")
        Kt, Gt = ard_kernels(coordinates_of(kernels), u, w, query_coordinates_of(kernels, test), "cosine")
    np.testing.assert_allclose(ard.predict(test, kernels), _sklearn_ridge_predictions(ard, kernels, train, K, G, Kt, Gt),
                               atol=1e-3)
    torch.save(ard.to_state(), tmp_path / "m.pt")
    back = PoseRegressor.from_state(torch.load(tmp_path / "m.pt", weights_only=True))
    assert np.array_equal(back.predict(test, kernels), ard.predict(test, kernels))
    assert back.hyperparameters() == ard.hyperparameters()


def test_depth_branch_search_predicts_from_its_learned_branch_and_its_state_round_trips(synthetic_split, cosine,
                                                                                        tmp_path):
    import numpy as np

    from rgbdpose.regression.weighting.depth_branch import depth_branch_kernels
    from rgbdpose.regression.pose import PoseRegressor

    regs, kernels, train, test = _fit_pair(synthetic_split, cosine, method="mkl-depth-e2e", steps=4)
    reg = regs["mkl-depth-e2e"]
    h = reg.hyperparameters()
    assert h["learned"]["steps_taken"] == 4 and h["rgb_scale"] == 1.0 and h["depth_scale"] == h["learned"]["kernel_scale"]
    assert reg.history_["objective"][-1] < reg.history_["objective"][0]
    # the prediction is a ridge on the fixed visual K and the depth branch at its learned scales
    L, e = reg.learned_, kernels.embedding
    assert L["n_components"] == int(e.dhog_dim_) and L["oos_neighbors"] == e.settings.dhog_oos_neighbors
    with torch.no_grad():
        G, Gt = depth_branch_kernels(train.dhog.double(), test.dhog.double(), L["graph_scale"], L["kernel_scale"],
                                     L["n_components"], poses=train.poses.double() if L["pose_prior"] else None,
                                     sigma_theta=L["sigma_theta"], oos_neighbors=L["oos_neighbors"])
    want = _sklearn_ridge_predictions(reg, kernels, train, kernels.train(1.0, None)[0], G, kernels.test(test, 1.0, None)[0], Gt)
    np.testing.assert_allclose(reg.predict(test, kernels), want, atol=1e-3)
    torch.save(reg.to_state(), tmp_path / "m.pt")
    back = PoseRegressor.from_state(torch.load(tmp_path / "m.pt", weights_only=True))
    assert np.array_equal(back.predict(test, kernels), reg.predict(test, kernels))


def test_end_to_end_searches_refuse_what_they_cannot_learn_on(synthetic_split):
    from rgbdpose.kernels.settings import KernelSettings
    from rgbdpose.kernels.stage import ImageKernels
    from rgbdpose.regression.pose import PoseRegressor
    from rgbdpose.regression.settings import RegressionSettings

    train, _, emb = synthetic_split
    with pytest.raises(ValueError, match="heldout must be cross-elevation or kfold"):
        PoseRegressor("mkl-depth-e2e", RegressionSettings(heldout="loo")).fit(train, ImageKernels(emb, train))
    with pytest.raises(ValueError, match="kernels.normalize none or cosine"):
        PoseRegressor("mkl-ard").fit(train, ImageKernels(emb, train, KernelSettings(normalize="trace")))


def test_m_measure_candidates_keep_each_kernels_path_across_a_grid(monkeypatch):
    """A grid search's memo makes one single-kernel path per (kernel, scale, λ grid), and the errors
    and weights are those computed without it."""
    import rgbdpose.regression.heldout.pairs as st

    K1, G1, V = _kernels(seed=1)
    K2, G2, _ = _kernels(seed=2)
    Ks, Gs = {0.5: K1, 2.0: K2}, {0.5: G1, 2.0: G2}
    rel = torch.tensor([1e-3, 1e-2, 1e-1], dtype=torch.float64)
    plain = {(r, d): MMeasureWeighting().candidate_errors(LeaveOneOutKernels(Ks[r], Gs[d]), V, rel, 0.01) for r in Ks for d in Gs}
    calls = []
    real = st.loo_path_predictions
    monkeypatch.setattr(st, "loo_path_predictions", lambda k, *a: calls.append(k) or real(k, *a))
    memo = {}
    for (r, d), (err, ws) in plain.items():
        err2, ws2 = MMeasureWeighting().candidate_errors(LeaveOneOutKernels(Ks[r], Gs[d]), V, rel, 0.01, memo=(r, d, memo))
        assert err2 == err
        for a, b in zip(ws2, ws):
            torch.testing.assert_close(a, b, rtol=0, atol=0)
    single = [k for k in calls if any(k is x for x in (K1, K2, G1, G2))]
    assert len(single) == 4  # K at two scales, G at two scales; without the memo 8


def test_ard_on_folds_with_fewer_embedding_dimensions_than_the_whole_set(synthetic_split, emb_kwargs, tmp_path):
    """Per-instance models: with embedding dimensions at "auto" a fold's eigenmap holds fewer
    dimensions than the whole set's; the dimensions no fold learned keep the start's scale."""
    import math
    from dataclasses import replace

    from rgbdpose.cache import StageCache
    from rgbdpose.config import Config
    from rgbdpose.embedding.category import CategoryEmbedding
    from rgbdpose.embedding.settings import EmbeddingSettings
    from rgbdpose.experiment.fitting import fold_kernels
    from rgbdpose.kernels.stage import ImageKernels
    from rgbdpose.regression.pose import PoseRegressor
    from rgbdpose.regression.settings import GuardSettings, LearnedSettings, RegressionSettings
    from rgbdpose.regression.search.searches import pad_log_scales
    from rgbdpose.kernels.settings import KernelSettings

    train, test, _ = synthetic_split
    cfg = replace(Config(), embedding=EmbeddingSettings(**{**emb_kwargs, "dhog_dim": "auto"}),
                  kernels=KernelSettings(set_kernel="exact"))  # mkl-ard reads exact kernels
    with pytest.warns(UserWarning):
        emb = CategoryEmbedding(cfg.embedding).fit(train)
    kernels = ImageKernels(emb, train, cfg.kernels)
    folds = fold_kernels("obj", train, kernels, cfg, StageCache(tmp_path, "embeddings", "t"), "k")
    fold_dims = folds.folds[0][2].depth_coordinates.shape[-1]
    assert fold_dims < kernels.depth_coordinates.shape[-1]  # the case: 29 against 59 here
    settings = RegressionSettings(learned=LearnedSettings(steps=10, scale_evaluations=2, learn_alpha=True, learn_bandwidths=True),
                                  ard=GuardSettings(steps=2, patience=None, monitor_sectors=0))
    ard = PoseRegressor("mkl-ard", settings).fit(train, kernels, folds)
    u = ard.learned_["depth_log_scales"]
    assert u.shape == (kernels.depth_coordinates.shape[-1],)
    start = math.log(ard.learned_["start"]["depth_scale"])
    assert torch.all(u[fold_dims:] == start) and not torch.all(u[:fold_dims] == start)
    assert ard.predict(test, kernels).shape == (len(test),)
    torch.testing.assert_close(pad_log_scales(torch.tensor([1.0, 2.0]), 4, 0.5), torch.tensor([1.0, 2.0, 0.5, 0.5]))


def test_mean_diagonals_without_the_full_kernels():
    """The λ scales of the grid's candidates, from diagonals and row norms: MKR's equals the mean
    diagonal of M Mᵀ to rounding, a weighted sum's equals it exactly."""
    from rgbdpose.regression.kernel_sum import combined_mean_diag, weighted_sum
    from rgbdpose.regression.ridge.estimators import mean_diag, mkr_effective, mkr_mean_diag

    g = torch.Generator().manual_seed(3)
    X, Z = torch.randn(40, 6, generator=g, dtype=torch.float64), torch.randn(40, 3, generator=g, dtype=torch.float64)
    K, G = torch.exp(-torch.cdist(X, X) ** 2 / 4), torch.exp(-torch.cdist(Z, Z) ** 2 / 2)
    assert mkr_mean_diag(K, G) == pytest.approx(mean_diag(mkr_effective(K, G)), rel=1e-14)
    for w in ([0.3, 0.7], [1.0, 0.0], [0.05, 0.95]):
        w = torch.tensor(w, dtype=torch.float64)
        assert combined_mean_diag(K, G, w) == mean_diag(weighted_sum([K, G], w))
