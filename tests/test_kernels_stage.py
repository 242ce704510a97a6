"""The kernel stage: grid kernels equal single-bandwidth kernels, normalisations, leave-self-out rows."""

import pytest
import torch

from rgbdpose.embedding.category import CategoryEmbedding
from rgbdpose.embedding.settings import EmbeddingSettings
from rgbdpose.kernels import median_heuristic, normalize_kernel, rbf_kernel, set_kernel, set_kernel_diag
from rgbdpose.kernels.settings import KernelSettings
import rgbdpose.kernels.stage as stage_mod
from rgbdpose.cache import StageCache
from rgbdpose.kernels.stage import ImageKernels


@pytest.fixture(scope="module")
def data(synthetic_split):
    return synthetic_split


def test_grid_set_kernel_equals_one_pass_per_sigma():
    g = torch.Generator().manual_seed(0)
    y = torch.randn(5, 4, 3, generator=g, dtype=torch.float64)
    v = torch.rand(5, 4, generator=g) > 0.2
    sig = torch.tensor([0.5, 1.0, 3.0], dtype=torch.float64)
    stack = set_kernel(y, v, y[:3], v[:3], sig)
    diag = set_kernel_diag(y, v, sig)
    for j, s in enumerate(sig.tolist()):
        torch.testing.assert_close(stack[j], set_kernel(y, v, y[:3], v[:3], s))
        torch.testing.assert_close(diag[j], set_kernel_diag(y, v, s))


def test_kernels_are_exact_at_grid_nodes_and_between_them(data, cosine):
    train, test, emb = data
    kern = ImageKernels(emb, train, cosine)
    Y, Z = emb.train_embeddings()
    s_rgb, s_d = float(median_heuristic(Y, train.valid)), float(median_heuristic(Z))
    nodes = kern.rgb_nodes.tolist()
    mid = (nodes[1] * nodes[2]) ** 0.5  # between two grid nodes: computed on demand, not interpolated
    for r in nodes + [mid, 9.0]:
        K, G = kern.train(r, 0.5)
        raw = set_kernel(Y, train.valid, Y, train.valid, s_rgb * r).double()
        d = torch.diagonal(raw)
        torch.testing.assert_close(K, normalize_kernel(raw, d, d), atol=1e-6, rtol=1e-6)  # float32 coordinates
        torch.testing.assert_close(G, rbf_kernel(Z.double(), Z.double(), s_d * 0.5), atol=1e-9, rtol=1e-9)
    assert mid in kern.rgb_nodes.tolist() and 9.0 in kern.rgb_nodes.tolist()  # kept for the next call
    Yt, _ = emb.transform(test)
    Kt, _ = kern.test(test, mid)
    raw_t = set_kernel(Yt, test.valid, Y, train.valid, s_rgb * mid).double()
    want = normalize_kernel(raw_t, set_kernel_diag(Yt, test.valid, s_rgb * mid).double(),
                            set_kernel_diag(Y, train.valid, s_rgb * mid).double())
    torch.testing.assert_close(Kt, want, atol=1e-6, rtol=1e-6)
    with pytest.raises(ValueError, match="positive"):
        kern.train(-1.0)


def test_normalisations(data, cosine):
    train, test, emb = data
    cos = ImageKernels(emb, train, cosine)
    K, _ = cos.train()
    torch.testing.assert_close(torch.diagonal(K), torch.ones(len(train), dtype=torch.float64))
    tr = ImageKernels(emb, train, KernelSettings(normalize="trace"))
    assert torch.diagonal(tr.train()[0]).mean().item() == pytest.approx(1.0)
    cen = ImageKernels(emb, train, KernelSettings(normalize="center"))
    Kc, Gc = cen.train()
    torch.testing.assert_close(Kc.mean(0), torch.zeros(len(train), dtype=torch.float64), atol=1e-10, rtol=0)
    torch.testing.assert_close(Gc.mean(1), torch.zeros(len(train), dtype=torch.float64), atol=1e-10, rtol=0)
    # test-row centring is feature-space centring: with an explicit linear feature map the centred
    # test kernel equals the inner products of the centred features
    g = torch.Generator().manual_seed(1)
    phi, phi_t = torch.randn(6, 4, generator=g, dtype=torch.float64), torch.randn(3, 4, generator=g, dtype=torch.float64)
    mu = phi.mean(0)
    Ktr, Kte = phi @ phi.T, phi_t @ phi.T
    want = (phi_t - mu) @ (phi - mu).T
    got = Kte - Ktr.mean(0)[None] - Kte.mean(1, keepdim=True) + Ktr.mean()
    torch.testing.assert_close(got, want)
    Kt, Gt = cen.test(test)
    assert Kt.shape == Gt.shape == (len(test), len(train))


def test_depth_out_of_sample_rows_change_g_only(data):
    train, test, emb = data
    base = ImageKernels(emb, train, KernelSettings(normalize="cosine"))
    dep = ImageKernels(emb, train, KernelSettings(normalize="cosine", train_rows="depth-out-of-sample"))
    assert torch.equal(dep.visual_coordinates, base.visual_coordinates)
    torch.testing.assert_close(dep.depth_coordinates, emb.global_.transform_leave_one_out(), rtol=0, atol=0)
    assert not torch.allclose(dep.depth_coordinates, base.depth_coordinates)
    K0, G0 = base.train()
    K1, G1 = dep.train()
    assert torch.equal(K0, K1) and not torch.allclose(G0, G1)
    # the test rows are embedded the same way in both: only the bandwidth (median of the training rows) moves
    assert torch.equal(base.test(test)[0], dep.test(test)[0])


def test_leave_self_out_rows_and_raw_depth(data):
    train, test, emb = data
    oos = ImageKernels(emb, train, KernelSettings(normalize="cosine", train_rows="out-of-sample"))
    Yo, Zo = emb.transform_leave_one_out(train)
    Y, Z = emb.train_embeddings()
    assert Yo.shape == Y.shape and Zo.shape == Z.shape
    assert not torch.allclose(Yo[train.valid], Y[train.valid])
    # the global leave-one-out point is the weighted mean over the other images only
    g = emb.global_
    logits = -torch.cdist(g.train_X_, g.train_X_).square() / (2 * g.sigma_**2)
    logits.fill_diagonal_(-float("inf"))
    top = logits.topk(g.oos_neighbors, dim=1)
    want = (torch.softmax(top.values, 1)[..., None] * g.embedding_[top.indices]).sum(1)
    torch.testing.assert_close(Zo, want)
    # an image embedded without its own nodes equals embedding it against a training set that lacks them
    from rgbdpose.embedding.out_of_sample import embed_out_of_sample

    loc = emb.local_
    n, k = train.valid.shape
    node_img = torch.arange(n)[:, None].expand(n, k)[train.valid]
    keep = node_img != 3
    one = embed_out_of_sample(loc.train_features_[keep], loc.embedding_[keep], train.gb[3:4], train.keypoints[3:4],
                              train.valid[3:4], sigma_x=loc.sigma_x, sigma_f=loc.sigma_f_, n_neighbors=loc.n_neighbors,
                              alpha=loc.alpha)
    torch.testing.assert_close(Yo[3:4], one)
    assert oos.K.shape == (len(train), len(train))
    raw = ImageKernels(emb, train, KernelSettings(normalize="cosine", depth_features="raw"))
    s = float(median_heuristic(train.dhog))
    torch.testing.assert_close(raw.G, rbf_kernel(train.dhog.double(), train.dhog.double(), s), atol=1e-9, rtol=1e-9)
    assert raw.test(test)[1].shape == (len(test), len(train))


def test_stats_report_off_diagonal_values(data, cosine):
    train, test, emb = data
    kern = ImageKernels(emb, train, cosine)
    st = kern.stats(test)
    K = kern.K
    off = K[~torch.eye(len(train), dtype=torch.bool)]
    assert st["K"]["mean"] == pytest.approx(float(off.mean()))
    assert st["K_test"]["max"] <= 1.0 + 1e-9 and set(st) == {"K", "G", "K_test", "G_test"}


def test_dhog_pose_prior_is_its_own_switch(data, emb_kwargs):
    """dhog_pose_prior=False fits the depth graph without poses while the local graph keeps its
    prior; True (or None with pose_prior=True) uses them: the depth embeddings differ."""
    from rgbdpose.embedding import GlobalEmbedding

    train, _, _ = data
    off = CategoryEmbedding(EmbeddingSettings(**emb_kwargs, dhog_pose_prior=False)).fit(train)
    on = CategoryEmbedding(EmbeddingSettings(**emb_kwargs, dhog_pose_prior=None)).fit(train)
    plain = GlobalEmbedding(n_components=emb_kwargs["dhog_dim"], oos_neighbors=20).fit(train.dhog, None)
    torch.testing.assert_close(off.global_.embedding_, plain.embedding_)
    assert not torch.allclose(on.global_.embedding_.abs(), off.global_.embedding_.abs(), atol=1e-3)
    torch.testing.assert_close(off.local_.embedding_, on.local_.embedding_)  # the local prior is untouched


def test_a_differentiable_test_pass_is_kept_for_the_plain_call(data, monkeypatch, cosine):
    """test() at a scale given as a tensor that asks for a gradient keeps its rows: a later plain
    call at that scale (learned MKL's inner run) reuses them instead of a second pass, and they
    equal a fresh kernel stage's rows at that scale."""
    import rgbdpose.kernels.stage as ik

    train, test, emb = data
    kern = ImageKernels(emb, train, cosine)
    kern.test(test)  # the memo of `test` at the fixed scale
    r = torch.tensor(1.7, dtype=torch.float64, requires_grad=True)
    Kt_grad, _ = kern.test(test, r)
    assert Kt_grad.requires_grad
    calls = []
    real = ik.set_kernel
    monkeypatch.setattr(ik, "set_kernel", lambda *a, **k: calls.append(1) or real(*a, **k))
    Kt, _ = kern.test(test, 1.7)
    assert calls == []  # no second pass over the feature pairs
    monkeypatch.setattr(ik, "set_kernel", real)
    fresh, _ = ImageKernels(emb, train, cosine).test(test, 1.7)
    torch.testing.assert_close(Kt, fresh, atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(Kt, Kt_grad.detach(), atol=0, rtol=0)


def _learn_step(kern, features, r0):
    """Kernels at a learnable visual scale r0 (train and test) and the gradient of a fixed loss in it."""
    r = torch.tensor(r0, dtype=torch.float64, requires_grad=True)
    K, _ = kern.train(r, None)
    Kt, _ = kern.test(features, r, None)
    w = torch.linspace(-1.0, 1.0, K.numel(), dtype=torch.float64).reshape(K.shape)
    loss = (w * K).sum() + Kt.square().sum()
    (g,) = torch.autograd.grad(loss, r)
    return K.detach(), Kt.detach(), float(g)


def test_a_stored_kernel_stage_gives_the_same_kernels_and_gradients_without_a_pass(data, cosine, monkeypatch, tmp_path):
    train, test, emb = data
    first = ImageKernels(emb, train, cosine)
    K0, Kt0 = first.train(1.7)[0], first.test(test, 1.7)[0]
    Kl0, Ktl0, g0 = _learn_step(first, test, 0.8)
    assert first.passes > 0
    store = first.store()
    # a round trip through a cache file keeps every value (stored in the coordinates' dtype)
    cache = StageCache(tmp_path, "kernels", "t")
    cache.save("g", {"k": 1}, store)
    loaded = cache.load("g", {"k": 1})

    def no_pass(*a, **k):
        raise AssertionError("a stored kernel stage made a pass over the feature pairs")

    for name in ("set_kernel", "set_kernel_with_slope", "exact_set_kernel"):
        monkeypatch.setattr(stage_mod, name, no_pass)
    again = ImageKernels(emb, train, cosine, store=loaded)
    torch.testing.assert_close(again.train(1.7)[0], K0, rtol=0, atol=0)
    torch.testing.assert_close(again.test(test, 1.7)[0], Kt0, rtol=0, atol=0)
    Kl1, Ktl1, g1 = _learn_step(again, test, 0.8)
    torch.testing.assert_close(Kl1, Kl0, rtol=0, atol=0)
    torch.testing.assert_close(Ktl1, Ktl0, rtol=0, atol=0)
    assert g1 == g0
    assert again.passes == 0
    # another feature set's rows are not taken from the store: they need a pass
    with pytest.raises(AssertionError, match="made a pass"):
        again.test(train.subset(torch.arange(5)), 1.7)


def test_a_store_of_other_coordinates_is_ignored(data, cosine):
    train, test, emb = data
    store = ImageKernels(emb, train, cosine).store()
    store["sigma_rgb"] = store["sigma_rgb"] * 1.01  # as if made from another embedding
    other = ImageKernels(emb, train, cosine, store=store)
    assert other.passes == 1  # computed its own training kernel
    fresh = ImageKernels(emb, train, cosine)
    torch.testing.assert_close(other.train()[0], fresh.train()[0], rtol=0, atol=0)


def test_a_stored_stage_without_row_normalisation_never_embeds_the_test_features(data, monkeypatch):
    """Under normalize=none (the default) the stored rows make the out-of-sample neighbour search
    of the test images' local features unnecessary: it is not run."""
    train, test, emb = data
    plain = KernelSettings(normalize="none", set_kernel="exact")  # a store holds exact passes
    first = ImageKernels(emb, train, plain)
    want = first.test(test, 1.0)[0]
    _, want_learn, g0 = _learn_step(first, test, 0.8)
    store = first.store()
    again = ImageKernels(emb, train, plain, store=store)

    def no_search(*a, **k):
        raise AssertionError("the test images' local features were embedded")

    monkeypatch.setattr(emb.local_, "transform", no_search)
    torch.testing.assert_close(again.test(test, 1.0)[0], want, rtol=0, atol=0)
    _, got_learn, g1 = _learn_step(again, test, 0.8)
    torch.testing.assert_close(got_learn, want_learn, rtol=0, atol=0)
    assert g1 == g0


def _refit_folds(train, emb_kwargs, cosine):
    """Cross-elevation folds with their own embeddings and kernel stages (what a run uses for its held-out folds)."""
    from rgbdpose.regression.heldout.fold_kernels import FoldKernels
    from rgbdpose.regression.heldout.paths import heldout_folds

    folds = []
    for tr, ho in heldout_folds(train.videos):
        part, held = train.subset(tr), train.subset(ho)
        emb = CategoryEmbedding(EmbeddingSettings(**emb_kwargs)).fit(part)
        folds.append((tr, ho, ImageKernels(emb, part, cosine), held))
    return folds, FoldKernels


def test_widening_refit_folds_makes_no_pass_over_the_whole_set(data, emb_kwargs, cosine):
    """A grid search that widens the visual axis on refit folds extends the folds' kernels only; the
    whole set's kernel at the new scale is made when it is read, with the values of a direct pass."""
    train, test, emb = data
    folds, FoldKernels = _refit_folds(train, emb_kwargs, cosine)
    full = ImageKernels(emb, train, cosine)
    fk = FoldKernels(folds, full, "refit")
    before = full.passes
    fk.add_rgb_scales([8.0])
    assert full.passes == before  # nothing computed on the whole set
    assert all(8.0 in kern.rgb_scales() for _, _, kern, _ in folds)  # the folds have the new scale
    K8 = full.train(8.0)[0]  # made on demand
    assert full.passes == before + 1
    torch.testing.assert_close(K8, ImageKernels(emb, train, cosine).train(8.0)[0], rtol=0, atol=0)
    # shared folds are slices of the whole set's kernels: those are extended at once
    shared = FoldKernels.shared(full, train.videos)
    n = full.passes
    shared.add_rgb_scales([16.0])
    assert full.passes == n + 1 and 16.0 in full.rgb_scales(computed=True)


@pytest.mark.parametrize("scale", [1.0, 2.0])
def test_a_stage_with_slopes_answers_a_gradient_at_its_nodes_without_a_pass(data, cosine, scale):
    """``slopes=True`` keeps S of every scale a pass makes: a differentiable request at a node (learned
    MKL's first evaluation) then makes no pass, with the values and the gradient of a stage that
    makes one."""
    train, test, emb = data
    plain, sloped = ImageKernels(emb, train, cosine), ImageKernels(emb, train, cosine, slopes=True)
    assert scale in plain.rgb_scales() and scale in sloped.rgb_scales()  # nodes of the stage (the scale grid)
    plain.test(test), sloped.test(test)
    n_plain, n_sloped = plain.passes, sloped.passes
    K0, Kt0, g0 = _learn_step(plain, test, scale)
    K1, Kt1, g1 = _learn_step(sloped, test, scale)
    assert plain.passes == n_plain + 2  # the training kernel and the test rows, again, with S
    assert sloped.passes == n_sloped  # none
    torch.testing.assert_close(K1, K0, rtol=0, atol=0)
    torch.testing.assert_close(Kt1, Kt0, rtol=0, atol=0)
    assert g1 == g0
    # the plain kernels at the nodes are the same with or without the slopes
    torch.testing.assert_close(sloped.train(0.5)[0], plain.train(0.5)[0], rtol=0, atol=0)
    torch.testing.assert_close(sloped.test(test, 0.5)[0], plain.test(test, 0.5)[0], rtol=0, atol=0)


def test_folds_from_the_shared_neighbour_search_equal_their_own_searches(data, emb_kwargs, tmp_path, monkeypatch):
    """The category's embedding fitted with the folds as blocks keeps its nodes' neighbours within
    each fold; the refit folds' graphs and held-out rows then make no search of their own and give
    the same embeddings and kernels, to the bit."""
    from dataclasses import replace

    import rgbdpose.embedding.graph as graph_mod
    import rgbdpose.embedding.out_of_sample as oos_mod
    from rgbdpose.config import Config
    from rgbdpose.experiment.fitting import embed_group, fold_blocks, fold_kernels

    train, _, _ = data
    cfg = replace(Config(), embedding=EmbeddingSettings(**emb_kwargs))
    blocks = fold_blocks(train, cfg)
    assert torch.equal(blocks, train.videos.long())  # cross-elevation: a fold per video
    cache = StageCache(tmp_path / "e", "embeddings", "t")
    shared, _, reused = embed_group("obj", train, cfg, cache, "k", blocks=blocks)
    assert not reused and shared.local_.block_neighbours_ is not None
    again, _, reused = embed_group("obj", train, cfg, cache, "k", blocks=blocks)
    assert reused and again.local_.block_neighbours_ is None  # a cached state holds no lists
    plain = CategoryEmbedding(cfg.embedding).fit(train)
    assert torch.equal(shared.train_embeddings()[0], plain.train_embeddings()[0])

    searches = []
    for mod in (graph_mod, oos_mod):
        real = mod.knn_search
        monkeypatch.setattr(mod, "knn_search", lambda *a, _real=real, **k: searches.append(1) or _real(*a, **k))
    a = fold_kernels("obj", train, ImageKernels(plain, train, cfg.kernels), cfg,
                     StageCache(tmp_path / "a", "embeddings", "t"), "k")
    n_plain = len(searches)
    b = fold_kernels("obj", train, ImageKernels(shared, train, cfg.kernels), cfg,
                     StageCache(tmp_path / "b", "embeddings", "t"), "k")
    assert n_plain == 4 and len(searches) == n_plain  # two graphs and two held-out sets, then none
    for (_, _, ka, ha), (_, _, kb, hb) in zip(a.folds, b.folds):
        assert torch.equal(ka.embedding.train_embeddings()[0], kb.embedding.train_embeddings()[0])
        for x, y in zip((*ka.train(), *ka.test(ha)), (*kb.train(), *kb.test(hb))):
            assert torch.equal(x, y)
