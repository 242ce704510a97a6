"""PoseRegressor end to end on synthetic descriptors whose geometry encodes the pose (the
``synthetic_split`` fixture of conftest.py)."""

import numpy as np
import pytest
import torch

from rgbdpose.embedding.category import CategoryEmbedding
from rgbdpose.embedding.settings import EmbeddingSettings
from rgbdpose.errors import NotFittedError
from rgbdpose.evaluation.metrics import pose_accuracy
from rgbdpose.kernels.settings import KernelSettings
from rgbdpose.kernels.stage import ImageKernels
from rgbdpose.regression.registry import KERNEL_METHODS
from rgbdpose.regression.pose import PoseRegressor
from rgbdpose.regression.settings import LearnedSettings, RegressionSettings

@pytest.fixture(scope="module")
def data(synthetic_split):
    return synthetic_split


@pytest.fixture(scope="module")
def kernels(data, cosine):
    train, _, emb = data
    return ImageKernels(emb, train, cosine)


@pytest.mark.parametrize("tuning", ["grid", "fixed"])
@pytest.mark.parametrize("method", ["dhog", "gsgb", "mkr", "mkl-f", "mkl-m", "mkl-learned", "mkl-avg", "mkl-ca"])
def test_methods_recover_pose(data, kernels, method, tuning):
    train, test, emb = data
    reg = PoseRegressor(method, RegressionSettings(tuning=tuning, learned=LearnedSettings(steps=30))).fit(train, kernels)
    acc = pose_accuracy(reg.predict(test, kernels), test.poses.numpy())
    assert np.median(acc) > 90, (method, np.median(acc))
    if reg.weights_ is not None:
        assert reg.weights_.sum().item() == pytest.approx(1.0)
        assert (reg.weights_ >= 0).all()
    h = reg.hyperparameters()
    if tuning == "fixed" and method != "mkl-learned":
        assert h["alpha"] == 0.01 and h["rgb_scale"] == 1.0 and h["depth_scale"] == 1.0


def test_grid_selection_is_the_heldout_argmin(data, kernels):
    """The chosen (scales, λ) has the smallest held-out error of the searched table, and refitting
    gsGB by hand at those values gives the same predictions."""
    train, test, _ = data
    reg = PoseRegressor("gsgb", RegressionSettings(tuning="grid")).fit(train, kernels)
    table = reg.search_.table
    grid = reg.search_.grid  # the final axes, after any widening of an edge
    assert len(table) == len(grid["rgb_scale"]) * len(grid["alpha_rel"])
    assert set(reg.settings.alpha_grid) <= set(grid["alpha_rel"])
    best = min(table, key=lambda r: r["heldout_error_deg"])
    assert (reg.rgb_scale_, reg.alpha_rel_) == (best["rgb_scale"], best["alpha_rel"])
    from rgbdpose.regression import KernelRidge, angles_to_targets, targets_to_angles

    K, _ = kernels.train(reg.rgb_scale_)
    Kt, _ = kernels.test(test, reg.rgb_scale_)
    ridge = KernelRidge(alpha=best["alpha_rel"]).fit(K, angles_to_targets(train.poses))  # cosine: mean diag 1
    np.testing.assert_allclose(targets_to_angles(ridge.predict(Kt)).numpy(), reg.predict(test, kernels), atol=1e-8)


def test_heldout_schemes_go_through_the_regressor(data, kernels):
    """Each regression.heldout value reaches MKL-M's held-out MSE as its own scheme: with shared
    folds the weights equal m_measure_weights on the full kernels with that scheme's groups
    (loo: exact leave-one-out, not 5-fold)."""
    from rgbdpose.regression import angles_to_targets, loo_residuals
    from rgbdpose.regression.heldout.paths import kfold_groups
    from rgbdpose.regression.heldout.schemes import LeaveGroupsOut
    from rgbdpose.regression.weighting.closed_form import m_measure_from_mse, m_measure_weights

    train, _, _ = data
    K, G = kernels.train()
    V = angles_to_targets(train.poses)
    for heldout, groups in (("cross-elevation", train.videos), ("kfold", kfold_groups(len(train), 4, 0))):
        reg = PoseRegressor("mkl-m", RegressionSettings(tuning="fixed", heldout=heldout, cv=4)).fit(train, kernels)
        torch.testing.assert_close(reg.weights_, m_measure_weights([K, G], V, alpha=0.01, heldout=LeaveGroupsOut(groups)), atol=1e-5, rtol=1e-5)
    # loo M-measure equals the M-measure of exact closed-form leave-one-out MSEs
    mse = torch.stack([loo_residuals(k, V, 0.01).pow(2).sum(-1).mean() for k in (K, G)])
    reg = PoseRegressor("mkl-m", RegressionSettings(tuning="fixed", heldout="loo")).fit(train, kernels)
    torch.testing.assert_close(reg.weights_, m_measure_from_mse(mse))


def test_nn_pose_is_exact_on_training_images(data, kernels):
    train, _, _ = data
    K, G = kernels.train()
    for m in ("nn-pose", "nn-pose-gb", "nn-pose-dhog"):
        reg = PoseRegressor(m).fit(train, kernels)
        w = reg.weights_
        V = reg.regressor_.predict(w[0] * K + w[1] * G)
        ang = torch.rad2deg(torch.atan2(V[:, 1], V[:, 0])) % 360
        np.testing.assert_allclose(ang.numpy(), train.poses.numpy() % 360, atol=1e-6)


def _round_trip(obj_state):
    buf = __import__("io").BytesIO()
    torch.save(obj_state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=True)


@pytest.mark.parametrize("settings", [KernelSettings(), KernelSettings(normalize="center"),
                                      KernelSettings(train_rows="out-of-sample", depth_features="raw")])
def test_state_round_trip(data, settings):
    train, test, emb = data
    kern = ImageKernels(emb, train, settings)
    for m in ("mkl-f", "mkr", "mkl-learned"):
        reg = PoseRegressor(m, RegressionSettings(learned=LearnedSettings(steps=10))).fit(train, kern)
        back = PoseRegressor.from_state(_round_trip(reg.to_state()))
        kback = ImageKernels.from_state(_round_trip(kern.to_state()), CategoryEmbedding.from_state(_round_trip(emb.to_state())))
        np.testing.assert_array_equal(back.predict(test, kback), reg.predict(test, kern))


def test_states_of_the_keyword_era_still_load(data, kernels):
    """A checkpoint written when PoseRegressor took loose keyword arguments loads with the same
    settings (as RegressionSettings) and predicts the same; so does an embedding state whose
    params predate dhog_pose_prior (it followed pose_prior)."""
    train, test, emb = data
    reg = PoseRegressor("mkl-m", RegressionSettings(tuning="fixed", alpha=0.02, heldout="kfold", cv=4)).fit(train, kernels)
    state = reg.to_state()
    state["params"] = {"method": "mkl-m", "alpha": 0.02, "select": "fixed", "alpha_grid": [0.1, 1.0],
                       "heldout": "kfold", "cv": 4, "learned_steps": 300, "learned_lr": 0.05, "seed": 0}
    back = PoseRegressor.from_state(state)
    # that era learned λ and both scales, unbounded
    era = LearnedSettings(learn_alpha=True, learn_bandwidths=True, bounded=False)
    assert back.settings == RegressionSettings(tuning="fixed", alpha=0.02, alpha_grid=(0.1, 1.0), heldout="kfold", cv=4,
                                               learned=era)
    np.testing.assert_array_equal(back.predict(test, kernels), reg.predict(test, kernels))
    old = emb.to_state()
    old["params"] = {k: v for k, v in old["params"].items() if k != "dhog_pose_prior"}
    assert CategoryEmbedding.from_state(old).settings.depth_pose_prior is True


def test_errors(data, kernels, emb_kwargs, cosine):
    train, test, emb = data
    with pytest.raises(NotFittedError, match="fit"):
        PoseRegressor("mkr").predict(test, kernels)
    with pytest.raises(ValueError, match="unknown method"):
        PoseRegressor("svm").fit(train, kernels)
    with pytest.raises(ValueError, match="tuning"):
        RegressionSettings(tuning="bayes")
    one_video = train.subset(torch.nonzero(train.videos == 1).flatten())
    emb1 = CategoryEmbedding(EmbeddingSettings(**emb_kwargs)).fit(one_video)
    with pytest.raises(ValueError, match="cross-elevation"):
        PoseRegressor("mkl-m").fit(one_video, ImageKernels(emb1, one_video, cosine))
    with pytest.raises(ValueError, match="dhog_dim"):
        CategoryEmbedding(EmbeddingSettings(**{**emb_kwargs, "dhog_dim": 500})).fit(train)
    with pytest.raises(ValueError, match="normalize"):
        KernelSettings(normalize="l2")
    assert set(KERNEL_METHODS) >= {"dhog", "gsgb", "mkr", "mkl-f", "mkl-m", "mkl-learned"}


def test_rff_set_kernel_tracks_the_exact_one_and_round_trips(data, kernels):
    train, test, emb = data
    rff = ImageKernels(emb, train, KernelSettings(normalize="cosine", set_kernel="rff", rff_frequencies=4096))
    assert (rff.K - kernels.K).abs().mean() < 0.01
    (kt_e, _), (kt_r, _) = kernels.test(test), rff.test(test)
    assert (kt_r - kt_e).abs().mean() < 0.01
    assert rff.rgb_nodes.tolist() == [1.0]  # rff frequencies exist for one bandwidth only
    reg = PoseRegressor("mkl-f").fit(train, rff)
    acc = pose_accuracy(reg.predict(test, rff), test.poses.numpy())
    assert np.median(acc) > 90
    # A saved model rebuilds the same frequencies from its seed: identical predictions.
    back = ImageKernels.from_state(_round_trip(rff.to_state()), emb)
    np.testing.assert_array_equal(PoseRegressor.from_state(_round_trip(reg.to_state())).predict(test, back),
                                  reg.predict(test, rff))


def _rendered_like_batch(n=12, size=64, seed=0):
    """Textured discs on a dark background (a pose-free stand-in for rendered crops)."""
    g = torch.Generator().manual_seed(seed)
    low = torch.rand(n, 3, 8, 8, generator=g)
    rgb = torch.nn.functional.interpolate(low, size=(size, size), mode="bicubic", align_corners=False).clamp(0, 1)
    yy, xx = torch.meshgrid(torch.arange(size).float(), torch.arange(size).float(), indexing="ij")
    mask = (((xx - size / 2) ** 2 + (yy - size / 2) ** 2) < (size / 3) ** 2)[None, None].expand(n, 1, size, size)
    depth = torch.where(mask, 0.8 + 0.05 * torch.rand(n, 1, size, size, generator=g), torch.zeros(()))
    return {"rgb": rgb * mask, "depth": depth, "mask": mask.clone(), "pose": torch.arange(n) * 30.0,
            "video": torch.tensor([1, 4] * (n // 2)), "category": ["obj"] * n, "instance": ["obj_1"] * n,
            "path": [f"p{i}" for i in range(n)]}


def test_sift_local_descriptor_through_the_same_stages(cosine):
    from rgbdpose.features.descriptors import compute_features
    from rgbdpose.features.settings import FeatureSettings
    from rgbdpose.features.sift import SIFT_DIM

    batch = _rendered_like_batch()
    gb = compute_features(batch, FeatureSettings(n_keypoints=12))
    sift = compute_features(batch, FeatureSettings(n_keypoints=12, local="sift"))
    # Same keypoints and dHOG; only the local descriptor changes (204 -> 128 dims).
    assert torch.equal(sift.keypoints, gb.keypoints) and torch.equal(sift.valid, gb.valid)
    assert torch.equal(sift.dhog, gb.dhog)
    assert gb.gb.shape[-1] == 204 and sift.gb.shape == (12, 12, SIFT_DIM)
    assert torch.equal(sift.gb[~sift.valid], torch.zeros(int((~sift.valid).sum()), SIFT_DIM))
    # The embedding maps either to gb_dim dims, and the kernels and regression follow.
    emb = CategoryEmbedding(EmbeddingSettings(gb_dim=6, dhog_dim=4, n_neighbors=4)).fit(sift)
    y, _ = emb.train_embeddings()
    assert y.shape == (12, 12, 6) and emb.local_.train_features_.shape[1] == SIFT_DIM
    kernels = ImageKernels(emb, sift, cosine)
    pred = PoseRegressor("mkr").fit(sift, kernels).predict(sift, kernels)
    assert pred.shape == (12,) and np.isfinite(pred).all()
    with pytest.raises(ValueError, match="features.local"):
        compute_features(batch, FeatureSettings(local="surf"))


@pytest.mark.parametrize("heldout", ["cross-elevation", "kfold", "loo"])
def test_eta_sweep_under_every_heldout_scheme(data, kernels, heldout):
    """The weight sweep chooses λ per η with the run's held-out scheme (loo has no groups); its
    η = 1 end is a ridge on K alone at the λ that scheme picks."""
    from rgbdpose.regression.search.sweep import eta_sweep

    train, test, _ = data
    pred, alphas = eta_sweep(kernels, train, test, [0.0, 0.5, 1.0], RegressionSettings(heldout=heldout, cv=3))
    assert pred.shape == (3, len(test)) and (alphas > 0).all()
    acc = pose_accuracy(pred[-1], test.poses.numpy())
    assert np.median(acc) > 90


class _NanGradBelow(torch.autograd.Function):
    """Value 0; a NaN derivative below ``r = 0.2`` (an ill-conditioned solve far out on the axis)."""

    @staticmethod
    def forward(ctx, r):
        ctx.save_for_backward(r)
        return torch.zeros_like(r)

    @staticmethod
    def backward(ctx, g):
        (r,) = ctx.saved_tensors
        return torch.where(r < 0.2, torch.full_like(r, float("nan")), torch.zeros_like(r)) * g


def test_visual_scale_search_stops_at_a_derivative_that_is_not_finite(monkeypatch):
    """The search on L(r) = (log r + 2)^2 steps down from r = 1 (0.5, then 0.125); at 0.125 the
    derivative is NaN: the search ends there, keeps the lowest finite loss, reports it unbracketed
    (not a choice) and records the derivative as None, instead of stepping to a NaN scale."""
    import types

    import rgbdpose.regression.search.learned_search as search_mod

    monkeypatch.setattr(search_mod, "fused_heldout_loss", lambda heldout, built_rgb, *a: built_rgb)

    def kernels_at(r, d):
        if isinstance(r, torch.Tensor) and r.requires_grad:
            return (torch.log(r) + 2.0) ** 2 + _NanGradBelow.apply(r)
        return None

    def inner(r, d0, alpha0, w0, steps):
        return types.SimpleNamespace(scales=[1.0], alpha=0.01, weights=torch.tensor([0.5, 0.5], dtype=torch.float64),
                                     history={"loss": [0.0], "weights": [[0.5, 0.5]], "alpha": [0.01], "scales": [[1.0]], "lr": [1.0]})

    learned = types.SimpleNamespace(steps=10, scale_evaluations=5, loss="mse", optimizer="lbfgs", bounded=False,
                                    objective="heldout")  # the unbounded range reaches 0.125
    best, history = search_mod.learn_rgb_scale(types.SimpleNamespace(built=kernels_at), inner, None, [1.0, 1.0], 0.01, learned)
    scales = [e["rgb_scale"] for e in history["rgb_search"]]
    assert scales == pytest.approx([1.0, 0.5, 0.125])
    assert history["rgb_search"][-1]["grad_u"] is None
    assert best["rgb_scale"] == pytest.approx(0.125)  # its loss, (log 0.125 + 2)^2 = 0.0061, is finite and lowest
    assert best["unbracketed"]


def test_cosine_loss_has_a_finite_gradient_at_a_zero_prediction():
    from rgbdpose.regression.weighting.learned import heldout_loss

    V = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]], dtype=torch.float64)
    res = (V - torch.tensor([[0.0, 0.0], [0.1, 0.9], [0.5, 0.5]], dtype=torch.float64)).requires_grad_(True)
    loss = heldout_loss(res, V, "cosine")
    (g,) = torch.autograd.grad(loss, res)
    assert torch.isfinite(g).all()
    # the other rows: the cosine loss to the bit, 1 - cos of the angle; the zero row counts 1
    pred = V - res.detach()
    cos = (pred[1:] * V[1:]).sum(-1) / pred[1:].norm(dim=-1)
    assert float(loss.detach()) == pytest.approx(float((1.0 + (1.0 - cos).sum()) / 3), rel=1e-15)


def test_eta_sweep_heldout_errors_are_the_folds_error_at_each_eta(data, kernels):
    """With ``heldout=True`` the sweep also gives, at each η, the held-out error of the ridge on the
    η-weighted fold kernels at the λ used: the same number computed here from the shared folds."""
    from rgbdpose.regression import angles_to_targets
    from rgbdpose.regression.heldout.fold_kernels import FoldKernels
    from rgbdpose.regression.heldout.paths import fold_path_predictions, path_angular_error
    from rgbdpose.regression.search.sweep import eta_sweep

    train, test, _ = data
    pred, alphas, held = eta_sweep(kernels, train, test, [0.0, 0.5, 1.0], RegressionSettings(), heldout=True)
    pred2, alphas2 = eta_sweep(kernels, train, test, [0.0, 0.5, 1.0], RegressionSettings())
    assert (pred == pred2).all() and (alphas == alphas2).all()  # the extra output changes nothing else
    V = angles_to_targets(train.poses.double())
    pairs = FoldKernels.shared(kernels, train.videos).pairs(None, None)
    for e, a, h in zip([0.0, 0.5, 1.0], alphas, held):
        folds = [(tr, ho, e * kt[0] + (1 - e) * kt[1], e * kh[0] + (1 - e) * kh[1]) for tr, ho, kt, kh in pairs]
        assert h == pytest.approx(float(path_angular_error(fold_path_predictions(folds, V, [a]), V)[0]), rel=1e-9)
    assert len(set(held.tolist())) == 3  # each η gives its own error


def test_learned_prior_holds_eta_at_its_closed_form_centre(data, kernels):
    """regression.learned.prior_strength: a very strong prior returns its centre's weights (the
    F-measure's, or uniform for prior=average); none lets η move away from it."""
    from rgbdpose.regression import angles_to_targets
    from rgbdpose.regression.weighting.closed_form import f_measure_weights

    train, _, _ = data
    V = angles_to_targets(train.poses.double())
    f = f_measure_weights(list(kernels.train()), V)
    strong = PoseRegressor("mkl-learned", RegressionSettings(learned=LearnedSettings(steps=30, prior_strength=1e6)))
    torch.testing.assert_close(strong.fit(train, kernels).weights_, f.double().cpu(), atol=1e-4, rtol=0)
    avg = PoseRegressor("mkl-learned", RegressionSettings(
        learned=LearnedSettings(steps=30, prior_strength=1e6, prior="average"))).fit(train, kernels)
    torch.testing.assert_close(avg.weights_, torch.tensor([0.5, 0.5], dtype=torch.float64), atol=1e-4, rtol=0)
    free = PoseRegressor("mkl-learned", RegressionSettings(learned=LearnedSettings(steps=30, prior_strength=0.0)))
    assert float((free.fit(train, kernels).weights_ - f.double()).abs().max()) > 1e-3
