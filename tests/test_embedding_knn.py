"""Tests of the exact and approximate neighbour searches against a NumPy brute-force reference."""

import numpy as np
import pytest
import torch
from scipy.spatial.distance import cdist

from rgbdpose.embedding.graph import local_feature_graph
from rgbdpose.embedding.knn import approximate_knn, knn_recall, knn_search


def clustered(m=4000, f=24, n_centres=80, group_size=40, seed=0):
    """Points around random centres (a low-dimensional structure, like descriptors have)."""
    g = torch.Generator().manual_seed(seed)
    centres = torch.randn(n_centres, f, generator=g, dtype=torch.float64) * 3
    x = centres[torch.randint(0, n_centres, (m,), generator=g)] + torch.randn(m, f, generator=g, dtype=torch.float64)
    groups = torch.arange(m) // group_size
    return x, groups


def reference_knn(x, groups, k):
    d2 = cdist(x.numpy(), x.numpy(), "sqeuclidean")
    if groups is None:
        np.fill_diagonal(d2, np.inf)
    else:
        g = groups.numpy()
        d2[g[:, None] == g[None, :]] = np.inf
    idx = np.argsort(d2, 1, kind="stable")[:, :k]
    return np.take_along_axis(d2, idx, 1), idx


@pytest.mark.parametrize("use_groups", [True, False])
def test_approximate_knn_recall_and_exact_distances(use_groups):
    x, groups = clustered()
    groups = groups if use_groups else None
    d2, idx = approximate_knn(x, 10, groups, seed=3)
    ref_d2, ref_idx = reference_knn(x, groups, 10)
    recall = knn_recall(idx, torch.from_numpy(ref_idx))
    assert recall >= 0.95, recall
    # Never the point itself, never its own group, no repeats.
    rows = torch.arange(x.shape[0])[:, None]
    assert not (idx == rows).any()
    if groups is not None:
        assert not (groups[idx] == groups[:, None]).any()
    assert (idx.sort(1).values.diff(dim=1) > 0).all()
    # Returned distances are the true squared distances of the returned pairs, ascending,
    # and never better than the exact k-th neighbour allows.
    true = (x[:, None, :] - x[idx]).square().sum(-1)
    torch.testing.assert_close(d2, true, rtol=1e-10, atol=1e-10)
    assert (d2.diff(dim=1) >= 0).all()
    assert (d2 >= torch.from_numpy(ref_d2) - 1e-9).all()


def test_approximate_knn_is_exact_when_everything_fits_one_leaf():
    x, groups = clustered(m=60, group_size=6, seed=1)
    d2, idx = approximate_knn(x, 5, groups, leaf_size=64)
    ref_d2, ref_idx = reference_knn(x, groups, 5)
    assert knn_recall(idx, torch.from_numpy(ref_idx)) == 1.0
    np.testing.assert_allclose(d2.numpy(), ref_d2, rtol=1e-10, atol=1e-12)


def test_approximate_knn_is_deterministic_for_a_seed():
    x, groups = clustered(m=1500, seed=2)
    a = approximate_knn(x, 8, groups, seed=7)
    b = approximate_knn(x, 8, groups, seed=7)
    assert torch.equal(a[1], b[1]) and torch.equal(a[0], b[0])


def test_rows_the_trees_cannot_fill_fall_back_to_the_exact_search():
    # Two groups only, each bigger than a leaf: many leaves hold one group, so their points
    # find no eligible candidate there; the result must still be the exact answer's quality.
    x, _ = clustered(m=600, f=4, n_centres=2, seed=4)
    groups = (x[:, 0] > x[:, 0].median()).long()  # split along a coordinate: leaves are one-group
    d2, idx = approximate_knn(x, 3, groups, leaf_size=16, n_trees=1, refine=0, tree_dims=None)
    assert not (groups[idx] == groups[:, None]).any()
    ref_d2, ref_idx = reference_knn(x, groups, 3)
    assert knn_recall(idx, torch.from_numpy(ref_idx)) > 0.5
    assert torch.isfinite(d2).all()


def test_knn_search_matches_the_reference():
    x, groups = clustered(m=500, seed=5)
    d2, idx = knn_search(x, x, 6, groups, groups)
    ref_d2, ref_idx = reference_knn(x, groups, 6)
    np.testing.assert_allclose(d2.numpy(), ref_d2, rtol=1e-10, atol=1e-12)
    assert knn_recall(idx, torch.from_numpy(ref_idx)) == 1.0


def test_knn_recall_known_answer():
    found = torch.tensor([[1, 2], [3, 4]])
    exact = torch.tensor([[2, 9], [4, 3]])
    assert knn_recall(found, exact) == pytest.approx(0.75)
    with pytest.raises(ValueError, match="shape"):
        knn_recall(found, exact[:1])


def test_approximate_knn_bad_input():
    x, groups = clustered(m=100)
    with pytest.raises(ValueError, match="n_neighbors"):
        approximate_knn(x, 65, groups)  # more than a leaf
    with pytest.raises(ValueError, match="n_neighbors"):
        approximate_knn(x[:5], 5)
    with pytest.raises(ValueError, match="groups"):
        approximate_knn(x, 5, groups[:10])
    with pytest.raises(ValueError, match="floating"):
        approximate_knn(torch.ones(10, 3, dtype=torch.long), 2)
    with pytest.raises(ValueError, match="refine"):
        approximate_knn(x, 5, refine=-1)


def test_graph_with_approximate_knn():
    g = torch.Generator().manual_seed(0)
    # Small graph (42 nodes, one leaf): the approximate graph is the exact graph.
    feats = torch.randn(6, 7, 5, generator=g, dtype=torch.float64)
    locs = torch.rand(6, 7, 2, generator=g, dtype=torch.float64)
    valid = torch.ones(6, 7, dtype=torch.bool)
    valid[0, -2:] = False
    kw = dict(sigma_x=0.3, sigma_f="median", n_neighbors=4)
    exact = local_feature_graph(feats, locs, valid, **kw)
    approx = local_feature_graph(feats, locs, valid, knn="approx", **kw)
    torch.testing.assert_close(approx.to_dense(), exact.to_dense(), rtol=1e-12, atol=1e-12)
    # Larger graph: most edges agree.
    x, _ = clustered(m=3000, f=12, seed=6)
    feats, locs = x.view(100, 30, 12), torch.rand(100, 30, 2, generator=g, dtype=torch.float64)
    valid = torch.ones(100, 30, dtype=torch.bool)
    e = local_feature_graph(feats, locs, valid, **kw)
    a = local_feature_graph(feats, locs, valid, knn="approx", **kw)
    key = lambda t: set(map(tuple, t.indices().T.tolist()))  # noqa: E731
    ke, ka = key(e), key(a)
    assert len(ke & ka) / len(ke) > 0.95
    with pytest.raises(ValueError, match="knn"):
        local_feature_graph(feats, locs, valid, knn="annoy", **kw)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_approximate_knn_matches_the_cpu_quality():
    x, groups = clustered(m=3000, seed=8)
    d2, idx = approximate_knn(x.cuda(), 10, groups.cuda(), seed=1)
    assert idx.device.type == "cuda"
    _, ref_idx = reference_knn(x, groups, 10)
    assert knn_recall(idx.cpu(), torch.from_numpy(ref_idx)) >= 0.95
    assert not (groups[idx.cpu()] == groups[:, None]).any()
