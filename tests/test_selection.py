"""Honest selection: held-out folds embedded like the test, searches that bracket their optimum,
and the visual bandwidth of learned MKL found by its exact gradient."""

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from rgbdpose.embedding.category import CategoryEmbedding
from rgbdpose.embedding.settings import EmbeddingSettings
from rgbdpose.features.descriptors import FeatureSet
from rgbdpose.kernels.settings import KernelSettings
from rgbdpose.kernels.stage import ImageKernels
from rgbdpose.regression.heldout.fold_kernels import FoldKernels
from rgbdpose.regression import angles_to_targets
from rgbdpose.regression.heldout.paths import fold_residuals, heldout_folds
from rgbdpose.regression.weighting.learned import heldout_loss
from rgbdpose.regression.pose import PoseRegressor
from rgbdpose.regression.search.grid import SEARCH_LIMITS, widen_axis
from rgbdpose.regression.settings import LearnedSettings, RegressionSettings

PRIOR = dict(pose_prior=True, sigma_theta=30.0)  # added to the synthetic data's embedding settings


@pytest.fixture(scope="module")
def train(synthetic):
    p = np.arange(0, 360, 12.0)
    return FeatureSet.cat([synthetic(p, [1] * len(p), 0), synthetic(p + 4, [4] * len(p), 1)])


def _refit_folds(train, settings, cosine):
    folds = []
    for tr, ho in heldout_folds(train.videos):
        part = train.subset(tr)
        kern = ImageKernels(CategoryEmbedding(settings).fit(part), part, cosine)
        folds.append((tr, ho, kern, train.subset(ho)))
    full = ImageKernels(CategoryEmbedding(settings).fit(train), train, cosine)
    return FoldKernels(folds, full, "refit")


def _with_poses(fs: FeatureSet, idx, poses) -> FeatureSet:
    out = fs.subset(torch.arange(len(fs)))
    out.poses = out.poses.clone()
    out.poses[idx] = torch.as_tensor(poses, dtype=torch.float64)
    return out


def test_refit_folds_do_not_see_heldout_labels_and_shared_folds_do(train, emb_kwargs, cosine):
    """With the pose prior on, the held-out rows of a refit fold do not change when the held-out
    images' poses change (they are embedded out of sample, like a test image); the rows sliced
    from the whole training set's kernels do (its embedding used those poses)."""
    ho = torch.nonzero(train.videos == 4).flatten()
    g = torch.Generator().manual_seed(0)
    moved = _with_poses(train, ho, train.poses[ho][torch.randperm(len(ho), generator=g)])
    settings = EmbeddingSettings(**emb_kwargs, **PRIOR)
    refit = [_refit_folds(t, settings, cosine).pairs(1.0, 1.0) for t in (train, moved)]
    # the fold that holds out video 4: its held-out rows, K and G
    for m in (0, 1):
        torch.testing.assert_close(refit[0][1][3][m], refit[1][1][3][m], atol=0, rtol=0)
    shared = [FoldKernels.shared(ImageKernels(CategoryEmbedding(settings).fit(t), t, cosine), t.videos).pairs(1.0, 1.0)
              for t in (train, moved)]
    assert (shared[0][1][3][0] - shared[1][1][3][0]).abs().max() > 1e-3


def test_refit_fold_rows_are_the_fold_embeddings_out_of_sample_kernels(train, emb_kwargs, cosine):
    folds = _refit_folds(train, EmbeddingSettings(**emb_kwargs, **PRIOR), cosine)
    for (tr, ho, (Ktr, Gtr), (Kho, Gho)), (_, _, kern, held) in zip(folds.pairs(0.5, 2.0), folds.folds):
        emb = kern.embedding
        Yt, Zt = emb.transform(held)
        Y, Z = emb.train_embeddings()
        from rgbdpose.kernels import median_heuristic, normalize_kernel, rbf_kernel, set_kernel, set_kernel_diag

        sig = float(median_heuristic(Y, train.valid[tr])) * 0.5
        raw = set_kernel(Yt, held.valid, Y, train.valid[tr], sig).double()
        want = normalize_kernel(raw, set_kernel_diag(Yt, held.valid, sig).double(),
                                set_kernel_diag(Y, train.valid[tr], sig).double())
        torch.testing.assert_close(Kho, want, atol=1e-6, rtol=1e-6)
        torch.testing.assert_close(Gho, rbf_kernel(Zt.double(), Z.double(), float(median_heuristic(Z)) * 2.0),
                                   atol=1e-9, rtol=1e-9)
        assert Ktr.shape == (len(tr), len(tr)) and Kho.shape == (len(ho), len(tr))


def test_fold_residuals_equal_a_direct_ridge_fit():
    g = torch.Generator().manual_seed(3)
    X = torch.randn(12, 3, generator=g, dtype=torch.float64)
    K = X @ X.T + torch.eye(12, dtype=torch.float64)
    V = torch.randn(12, 2, generator=g, dtype=torch.float64)
    groups = torch.arange(12) % 3
    folds = [(tr, ho, K[tr][:, tr], K[ho][:, tr]) for tr, ho in heldout_folds(groups)]
    res = fold_residuals(folds, V, 0.3)
    for tr, ho in heldout_folds(groups):
        B = torch.linalg.solve(K[tr][:, tr] + 0.3 * torch.eye(len(tr), dtype=torch.float64), V[tr])
        torch.testing.assert_close(res[ho], V[ho] - K[ho][:, tr] @ B)


def test_widen_extends_an_edge_and_stops_at_the_limit():
    assert widen_axis([1.0, 2.0, 4.0], 1.0, 0.1, 100.0, 2.0, 1) == [0.5, 1.0, 2.0, 4.0]
    assert widen_axis([1.0, 2.0, 4.0], 4.0, 0.1, 100.0, 2.0, 2) == [1.0, 2.0, 4.0, 8.0, 16.0]
    assert widen_axis([1.0, 2.0, 4.0], 2.0, 0.1, 100.0, 2.0, 1) is None  # interior: nothing to do
    assert widen_axis([1.0, 2.0, 4.0], 4.0, 0.1, 4.0, 2.0, 1) is None  # at the hard limit


def test_grid_search_brackets_an_optimum_outside_the_first_grid(train, emb_kwargs, cosine):
    """A λ grid that stops above the held-out optimum is widened until the choice is interior, and
    the choice equals the argmin of a dense reference search over λ at the chosen scale."""
    kern = ImageKernels(CategoryEmbedding(EmbeddingSettings(**emb_kwargs)).fit(train), train, cosine)
    high = tuple(float(x) for x in np.logspace(0, 1, 4))  # 1 ... 10: far too much ridge here
    reg = PoseRegressor("gsgb", RegressionSettings(tuning="grid", alpha_grid=high)).fit(train, kern)
    assert reg.alpha_rel_ < 1.0 and not reg.edges_["alpha"]
    grid = reg.search_.grid["alpha_rel"]
    assert min(grid) < reg.alpha_rel_ < max(grid)
    fixed = PoseRegressor("gsgb", RegressionSettings(tuning="grid", alpha_grid=high, widen_at_edges=False))
    fixed.fit(train, kern)
    assert fixed.edges_["alpha"] and fixed.alpha_rel_ == 1.0  # the unwidened search ends on its edge
    best = min((r for r in reg.search_.table if r["rgb_scale"] == reg.rgb_scale_), key=lambda r: r["heldout_error_deg"])
    assert best["alpha_rel"] == reg.alpha_rel_


def test_learned_visual_scale_finds_an_optimum_between_grid_nodes(train, emb_kwargs, cosine):
    """With little else learned (λ fixed, one L-BFGS iteration of η and the depth scale at each
    visual scale; the reference below holds them at their start), learned MKL's visual scale is a
    search on the exact dL/du: it lands at the minimum of the held-out loss
    over a dense reference grid of scales, between the grid's nodes, and not on a bound."""
    emb = CategoryEmbedding(EmbeddingSettings(**emb_kwargs)).fit(train)
    kern = ImageKernels(emb, train, cosine)
    # one inner iteration, λ fixed, no prior on η (the reference holds η at the uniform start)
    learned = LearnedSettings(steps=1, learn_alpha=False, learn_bandwidths=True, scale_evaluations=12, prior_strength=0.0)
    reg = PoseRegressor("mkl-learned", RegressionSettings(alpha=0.05, learned=learned))
    reg.fit(train, kern)
    V = angles_to_targets(train.poses.double())
    folds = FoldKernels.shared(kern, train.videos)

    def loss(r):
        pairs = [(tr, ho, 0.5 * k[0] + 0.5 * k[1], 0.5 * h[0] + 0.5 * h[1]) for tr, ho, k, h in folds.pairs(r, 1.0)]
        return float(heldout_loss(fold_residuals(pairs, V, 0.05), V, learned.loss))

    dense = np.exp(np.linspace(math.log(0.1), math.log(8.0), 81))
    values = [loss(r) for r in dense]
    ref = dense[int(np.argmin(values))]
    assert 0 < np.argmin(values) < len(dense) - 1, "the reference optimum must be interior"
    assert abs(math.log(reg.rgb_scale_ / ref)) < math.log(dense[1] / dense[0]) * 1.5
    assert loss(reg.rgb_scale_) <= min(values) * (1 + 1e-3)  # the search stops when a step is under 0.02 in log-scale
    nodes = [0.25, 0.5, 1.0, 2.0, 4.0]
    assert min(abs(math.log(reg.rgb_scale_ / n)) for n in nodes) > 0.05, "the optimum of this set is off the grid"
    assert not reg.edges_["rgb_scale"]
    lo, hi = SEARCH_LIMITS["scale"]
    assert lo < reg.rgb_scale_ < hi


def test_selection_edges_counts_each_axis_of_each_group():
    from rgbdpose.experiment.summary import selection_edges

    hyper = {"gsGB": {"a": {"on_edge": {"alpha": True, "rgb_scale": False, "depth_scale": False}},
                      "b": {"on_edge": {"alpha": False, "rgb_scale": True, "depth_scale": False}}},
             "MKR": {"a": {"on_edge": None}}}
    out = selection_edges(hyper)
    assert out["per_method"]["gsGB"]["alpha"] == {"on_edge": 1, "of": 2}
    assert out["per_method"]["gsGB"]["rgb_scale"] == {"on_edge": 1, "of": 2}
    assert "MKR" not in out["per_method"] and (out["on_edge"], out["of"]) == (2, 6)


def test_cosine_loss_is_blind_to_shrinkage_and_sees_the_angle():
    from rgbdpose.regression.weighting.learned import heldout_loss

    th = torch.tensor([0.0, 1.0, 2.5], dtype=torch.float64)
    V = torch.stack([torch.cos(th), torch.sin(th)], 1)
    shrunk = 0.5 * V  # the right directions, half length
    assert float(heldout_loss(V - shrunk, V, "cosine")) == pytest.approx(0.0, abs=1e-12)
    assert float(heldout_loss(V - shrunk, V, "mse")) == pytest.approx(0.25)
    off = torch.stack([torch.cos(th + 0.3), torch.sin(th + 0.3)], 1)
    assert float(heldout_loss(V - 2.0 * off, V, "cosine")) == pytest.approx(1 - math.cos(0.3))
    with pytest.raises(ValueError, match="loss"):
        heldout_loss(V - off, V, "l1")


def test_learned_visual_scale_out_of_budget_is_reported_on_an_edge(train, emb_kwargs, cosine):
    """A search that ends on its evaluation budget before the derivative changes sign, at its
    outermost scale, does not call that scale a choice: it is reported on an edge."""
    emb = CategoryEmbedding(EmbeddingSettings(**emb_kwargs)).fit(train)
    kern = ImageKernels(emb, train, cosine)
    for budget, flagged in ((1, True), (12, False)):
        learned = LearnedSettings(steps=1, learn_alpha=False, learn_bandwidths=True, scale_evaluations=budget)
        reg = PoseRegressor("mkl-learned", RegressionSettings(alpha=0.05, learned=learned))
        reg.fit(train, kern)
        search = reg.history_["rgb_search"]
        assert len(search) <= budget
        assert reg.edges_["rgb_scale"] is flagged
        assert reg.hyperparameters()["on_edge"]["rgb_scale"] is flagged
    # from far above this set's optimum the steps downhill grow: s / 2, / 4, / 16, ...
    # (unbounded: the bounded search would clamp a start of 30 to its range's end, 4)
    far = ImageKernels(emb, train, replace(cosine, rgb_bandwidth_scale=30.0))
    learned = LearnedSettings(steps=1, learn_alpha=False, learn_bandwidths=True, scale_evaluations=12, bounded=False)
    reg = PoseRegressor("mkl-learned", RegressionSettings(alpha=0.05, learned=learned))
    search = reg.fit(train, far).history_["rgb_search"]
    steps = np.diff(np.log([e["rgb_scale"] for e in search]))[:3]
    np.testing.assert_allclose(steps, -math.log(2.0) * np.array([1.0, 2.0, 4.0]), rtol=1e-9)
    assert not reg.edges_["rgb_scale"]


def test_learned_visual_scale_stops_where_the_loss_is_flat(train, emb_kwargs, cosine):
    """A visual kernel of learned weight ~0 (1e-9; food box in the default run: 7e-8) leaves the
    loss flat in its scale: the search stops at its first evaluation (|dL/du| is tiny, not 0)
    instead of walking to the limit, and the value is not reported on an edge."""
    emb = CategoryEmbedding(EmbeddingSettings(**emb_kwargs)).fit(train)
    kern = ImageKernels(emb, train, cosine)
    folds = FoldKernels.shared(kern, train.videos)
    V = angles_to_targets(train.poses.double())
    from rgbdpose.regression.weighting.learned import LearnedHyperparameters
    from rgbdpose.regression.search.learned_search import learn_rgb_scale

    def inner(r, d0, alpha0, weights0, steps):  # the inner run ends with all weight on depth
        return LearnedHyperparameters(weights=torch.tensor([1e-9, 1.0 - 1e-9], dtype=torch.float64), alpha=0.05,
                                      scales=[1.0], history={"loss": [0.0], "weights": [[0.0, 1.0]], "alpha": [0.05],
                                                                       "scales": [[1.0]], "lr": [0.05]})

    best, history = learn_rgb_scale(folds, inner, V, [1.0, 1.0], 0.05, LearnedSettings(scale_evaluations=5))
    assert [e["rgb_scale"] for e in history["rgb_search"]] == [1.0]
    assert history["rgb_search"][0]["grad_u"] != 0.0
    assert not best["unbracketed"] and not best["on_limit"]


def test_a_grid_search_does_not_depend_on_the_methods_before_it(train, emb_kwargs, cosine):
    """A search starts from the configured grid, not from every scale the shared kernel stage
    holds: scales another method's search (or a learned value) added leave the choice and the
    searched grid unchanged. Before, later methods of a run searched the earlier ones' widened axes."""
    emb = CategoryEmbedding(EmbeddingSettings(**emb_kwargs)).fit(train)
    settings = RegressionSettings(tuning="grid")
    fresh = PoseRegressor("mkr", settings).fit(train, ImageKernels(emb, train, cosine))
    used = ImageKernels(emb, train, cosine)
    used.add_rgb_scales([2.0**-5, 0.37, 23.0])  # as an earlier search or learned scale leaves it
    after = PoseRegressor("mkr", settings).fit(train, used)
    assert after.search_.grid == fresh.search_.grid
    assert (after.rgb_scale_, after.depth_scale_, after.alpha_rel_) == (fresh.rgb_scale_, fresh.depth_scale_, fresh.alpha_rel_)


def test_a_fold_too_small_for_its_embedding_names_the_fold(train, emb_kwargs):
    """An explicit dimension that the whole training set holds but a cross-elevation fold does
    not (each fold has half the images): the error names the fold, its scheme and its size."""
    from dataclasses import replace as _replace

    from rgbdpose.cache import StageCache
    from rgbdpose.config import Config
    from rgbdpose.errors import ExperimentError
    from rgbdpose.experiment.fitting import fold_kernels

    n = len(train)  # 60 images, 30 per elevation
    emb = EmbeddingSettings(**{**emb_kwargs, "dhog_dim": 40})
    cfg = _replace(Config(), embedding=emb)
    kernels = ImageKernels(CategoryEmbedding(emb).fit(train), train, cfg.kernels)
    with pytest.raises(ExperimentError, match=rf"held-out fold 1 of obj \(cross-elevation: .* on 30 training images of the {n}\)"):
        fold_kernels("obj", train, kernels, cfg, StageCache(None, "embeddings", "t"), "k")


def test_refit_folds_at_one_visual_scale_give_the_pairs_to_the_bit_and_the_depth_gradient(train, emb_kwargs, tmp_path):
    """pairs_at(r)(d), learned MKL's inner builder, is pairs(r, d): the values to the bit, the
    gradient in d to rounding (one shared γ for a fold's two depth kernels sums in another order)."""
    from rgbdpose.cache import StageCache
    from rgbdpose.config import Config
    from rgbdpose.experiment.fitting import fold_kernels

    # the exact set kernel: rff's visual kernel has one bandwidth, no gradient in it
    cfg = replace(Config(), embedding=EmbeddingSettings(**emb_kwargs), kernels=KernelSettings(set_kernel="exact"))
    kernels = ImageKernels(CategoryEmbedding(cfg.embedding).fit(train), train, cfg.kernels)
    folds = fold_kernels("obj", train, kernels, cfg, StageCache(tmp_path, "embeddings", "t"), "k")
    at = folds.pairs_at(0.7)

    def total(pairs):
        return sum(k.sum() for _, _, ktr, kho in pairs for k in ktr + kho)

    for d in (0.5, 1.3):
        da = torch.tensor(d, dtype=torch.float64, requires_grad=True)
        db = torch.tensor(d, dtype=torch.float64, requires_grad=True)
        fast, slow = at(da), folds.pairs(0.7, db)
        for (tr1, ho1, k1, h1), (tr2, ho2, k2, h2) in zip(fast, slow):
            assert torch.equal(tr1, tr2) and torch.equal(ho1, ho2)
            for x, y in zip(k1 + h1, k2 + h2):
                torch.testing.assert_close(x, y, rtol=0, atol=0)
        (ga,), (gb,) = torch.autograd.grad(total(fast), da), torch.autograd.grad(total(slow), db)
        assert float(ga) == pytest.approx(float(gb), rel=1e-13) and float(ga) != 0.0
