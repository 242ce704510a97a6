"""Tests of LocalFeatureEmbedding and GlobalEmbedding."""

import io
import math

import numpy as np
import pytest
import scipy.linalg
import torch
from sklearn.manifold import spectral_embedding

from rgbdpose.embedding import GlobalEmbedding, LocalFeatureEmbedding, NotFittedError


def manifold_images(n_img=30, k=12, f=16, noise=0.05, seed=0):
    """Features that are a smooth function of a pose angle plus noise (a 1-D manifold)."""
    g = torch.Generator().manual_seed(seed)
    theta = torch.linspace(0, 360, n_img + 1, dtype=torch.float64)[:-1]
    t = torch.deg2rad(theta)
    basis = torch.stack([torch.cos(t), torch.sin(t)], 1)
    w = torch.randn(k, 2, f, generator=g, dtype=torch.float64)
    b = torch.randn(k, f, generator=g, dtype=torch.float64)
    feats = b[None] + torch.einsum("nc,kcf->nkf", basis, w) + noise * torch.randn(n_img, k, f, generator=g, dtype=torch.float64)
    locs = torch.rand(k, 2, generator=g, dtype=torch.float64)[None].expand(n_img, k, 2).clone()
    valid = torch.ones(n_img, k, dtype=torch.bool)
    valid[::4, -2:] = False
    return feats, locs, valid, theta


def test_local_fit_shapes_state_and_padding():
    feats, locs, valid, theta = manifold_images()
    est = LocalFeatureEmbedding(n_components=8, sigma_x=0.2)
    assert est.fit(feats, locs, valid, theta) is est
    m = int(valid.sum())
    assert est.embedding_.shape == (m, 8) and est.train_features_.shape == (m, 16)
    assert est.train_embedding_.shape == (30, 12, 8)
    assert torch.count_nonzero(est.train_embedding_[~valid]) == 0
    torch.testing.assert_close(est.train_embedding_[valid], est.embedding_)
    assert est.sigma_f_ > 0 and est.eigenvalues_.shape == (8,)


def test_local_out_of_sample_of_training_images_lands_near_their_embedding():
    feats, locs, valid, theta = manifold_images(seed=1)
    est = LocalFeatureEmbedding(n_components=6, sigma_x=0.2, n_neighbors=6).fit(feats, locs, valid, theta)
    idx = torch.arange(0, 30, 3)
    y = est.transform(feats[idx], locs[idx], valid[idx])
    t = est.train_embedding_[idx]
    rel = ((y - t).norm() / t.norm()).item()
    assert rel < 0.35
    # Own training embedding is much nearer than the embedding of the opposite pose.
    far = est.train_embedding_[(idx + 15) % 30]
    own = (y - t).norm(dim=-1).sum(-1)
    opp = (y - far).norm(dim=-1).sum(-1)
    assert (own < 0.5 * opp).all()
    assert torch.count_nonzero(y[~valid[idx]]) == 0


def test_local_embedding_neighbours_are_pose_neighbours():
    """The nearest training image in the embedding is a pose neighbour (manifold recovered)."""
    feats, locs, valid, theta = manifold_images(n_img=36, seed=2)
    est = LocalFeatureEmbedding(n_components=8, sigma_x=0.2, n_neighbors=6, pose_prior=False).fit(feats, locs, valid)
    y = est.train_embedding_
    both = (valid[:, None] & valid[None]).unsqueeze(-1)
    dist = ((y[:, None] - y[None]).square() * both).sum((-1, -2))
    dist.fill_diagonal_(float("inf"))
    nearest = dist.argmin(1)
    dth = (theta[nearest] - theta).abs() % 360
    dth = torch.minimum(dth, 360 - dth)
    assert (dth <= 20.0 + 1e-9).float().mean() > 0.9


def test_local_state_roundtrip_weights_only():
    feats, locs, valid, theta = manifold_images(seed=3)
    est = LocalFeatureEmbedding(n_components=4, sigma_x=0.2).fit(feats, locs, valid, theta)
    buf = io.BytesIO()
    torch.save(est.to_state(), buf)
    buf.seek(0)
    est2 = LocalFeatureEmbedding.from_state(torch.load(buf, weights_only=True))
    assert est2.get_params() == est.get_params()
    torch.testing.assert_close(est2.transform(feats[:2], locs[:2], valid[:2]), est.transform(feats[:2], locs[:2], valid[:2]))
    with pytest.raises(ValueError, match="class"):
        GlobalEmbedding.from_state(est.to_state())
    # A state written before a hyperparameter existed loads with that parameter's default;
    # an unknown hyperparameter is still refused.
    old = est.to_state()
    del old["params"]["knn"]
    assert LocalFeatureEmbedding.from_state(old).knn == "exact"
    bad = est.to_state()
    bad["params"]["no_such_param"] = 1
    with pytest.raises(ValueError, match="state keys"):
        LocalFeatureEmbedding.from_state(bad)


def test_not_fitted_and_too_many_components_raise():
    feats, locs, valid, theta = manifold_images(n_img=4, k=5)
    with pytest.raises(NotFittedError, match="before fit"):
        LocalFeatureEmbedding().transform(feats, locs, valid)
    with pytest.raises(NotFittedError, match="before fit"):
        GlobalEmbedding().transform(torch.zeros(2, 3))
    with pytest.raises(ValueError, match="n_components"):
        LocalFeatureEmbedding(n_components=100).fit(feats, locs, valid, theta)
    with pytest.raises(ValueError, match="n_components"):
        GlobalEmbedding(n_components=75).fit(torch.randn(20, 5, dtype=torch.float64))


def global_data(n=40, seed=4):
    g = torch.Generator().manual_seed(seed)
    theta = torch.rand(n, generator=g, dtype=torch.float64) * 360
    t = torch.deg2rad(theta)
    w = torch.randn(2, 10, generator=g, dtype=torch.float64)
    x = torch.stack([torch.cos(t), torch.sin(t)], 1) @ w + 0.05 * torch.randn(n, 10, generator=g, dtype=torch.float64)
    return x, theta


def test_global_embedding_matches_sklearn_on_the_same_affinity():
    x, theta = global_data()
    est = GlobalEmbedding(n_components=3, pose_prior=False).fit(x)
    d2 = torch.cdist(x, x).square()
    iu = np.triu_indices(40, 1)
    sig = np.median(np.sqrt(d2.numpy()[iu]))
    assert est.sigma_ == pytest.approx(sig, rel=1e-12)
    w = np.exp(-d2.numpy() / (2 * sig**2))
    np.fill_diagonal(w, 0)
    ref = spectral_embedding(w, n_components=3, norm_laplacian=True, drop_first=True, random_state=0)
    assert np.max(scipy.linalg.subspace_angles(est.embedding_.numpy(), ref)) < 1e-6


def test_global_transform_is_weighted_mean_and_pose_prior_changes_graph():
    x, theta = global_data(seed=5)
    for nn in (None, 5):
        est = GlobalEmbedding(n_components=4, n_neighbors=nn, sigma=1.0).fit(x, theta)
        xt = x[:6] + 0.01
        z = est.transform(xt)
        w = np.exp(-(torch.cdist(xt, x).square().numpy()) / 2.0)
        if nn is not None:
            thr = np.sort(w, 1)[:, -nn][:, None]
            w = np.where(w >= thr, w, 0.0)
        ref = (w / w.sum(1, keepdims=True)) @ est.embedding_.numpy()
        np.testing.assert_allclose(z.numpy(), ref, atol=1e-10)
    e1 = GlobalEmbedding(n_components=4, pose_prior=True).fit(x, theta).embedding_
    e2 = GlobalEmbedding(n_components=4, pose_prior=False).fit(x, theta).embedding_
    assert not torch.allclose(e1.abs(), e2.abs(), atol=1e-3)
    with pytest.raises(ValueError, match="D = 10"):
        est.transform(torch.zeros(2, 3, dtype=torch.float64))


def test_global_oos_neighbors_known_answers():
    """k = 1: a training image maps onto its own embedding; k = n: the dense weighted mean."""
    from rgbdpose.embedding import GlobalEmbedding

    g = torch.Generator().manual_seed(3)
    th = torch.linspace(0, 2 * math.pi, 41)[:-1].double()
    x = torch.stack([torch.cos(th), torch.sin(th)], 1) @ torch.randn(2, 12, generator=g, dtype=torch.float64)
    ge = GlobalEmbedding(4, oos_neighbors=1).fit(x)
    torch.testing.assert_close(ge.transform(x), ge.embedding_)
    dense = GlobalEmbedding(4).fit(x)
    ge_all = GlobalEmbedding(4, oos_neighbors=40).fit(x)
    torch.testing.assert_close(ge_all.transform(x[:5] + 0.01), dense.transform(x[:5] + 0.01))
    back = GlobalEmbedding.from_state(ge.to_state())
    assert back.oos_neighbors == 1
