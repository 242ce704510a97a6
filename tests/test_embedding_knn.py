"""Tests of the exact and the faiss neighbour searches against a NumPy brute-force reference."""

import sys

import numpy as np
import pytest
import torch
from scipy.spatial.distance import cdist

from rgbdpose.embedding.graph import local_feature_graph
from rgbdpose.embedding.knn import FAISS_MISSING, approximate_knn, knn_recall, knn_search

try:
    import faiss
except ImportError:  # the tests of the exact search still run
    faiss = None
needs_faiss = pytest.mark.skipif(faiss is None, reason="knn=approx needs faiss: pip install 'rgbdpose[fast]'")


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


@needs_faiss
@pytest.mark.parametrize("use_groups", [True, False])
def test_approximate_knn_recall_and_exact_distances(use_groups):
    x, groups = clustered()
    groups = groups if use_groups else None
    d2, idx = approximate_knn(x, 10, groups, seed=3)
    ref_d2, ref_idx = reference_knn(x, groups, 10)
    assert idx.dtype == torch.long and d2.dtype == x.dtype
    recall = knn_recall(idx, torch.from_numpy(ref_idx))
    assert recall >= 0.98, recall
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


@needs_faiss
def test_small_problem_is_exact_and_groups_of_unequal_size():
    x, _ = clustered(m=60, seed=1)
    groups = torch.tensor([0] * 20 + [1] * 5 + [2] * 35)  # the largest group sets how many are asked for
    d2, idx = approximate_knn(x, 5, groups)
    ref_d2, ref_idx = reference_knn(x, groups, 5)
    assert knn_recall(idx, torch.from_numpy(ref_idx)) == 1.0
    np.testing.assert_allclose(d2.numpy(), ref_d2, rtol=1e-10, atol=1e-12)


@needs_faiss
def test_approximate_knn_is_deterministic_for_a_seed_and_restores_threads():
    x, groups = clustered(m=1500, seed=2)
    before = faiss.omp_get_max_threads()
    a = approximate_knn(x, 8, groups, seed=7)
    b = approximate_knn(x, 8, groups, seed=7, threads=2)  # the search's thread count changes nothing
    assert torch.equal(a[1], b[1]) and torch.equal(a[0], b[0])
    assert faiss.omp_get_max_threads() == before
    c = approximate_knn(x, 8, groups, seed=8)  # another insertion order: as good, maybe not identical
    _, ref_idx = reference_knn(x, groups, 8)
    assert knn_recall(c[1], torch.from_numpy(ref_idx)) >= 0.98


@needs_faiss
def test_rows_the_index_cannot_fill_fall_back_to_the_exact_search(monkeypatch):
    x, groups = clustered(m=800, seed=4)
    real = faiss.IndexHNSWFlat.search

    def lossy(self, q, k, *a, **kw):  # an index that returns nothing for every 7th query
        d, i = real(self, q, k, *a, **kw)
        i[::7] = -1
        return d, i

    monkeypatch.setattr(faiss.IndexHNSWFlat, "search", lossy)
    d2, idx = approximate_knn(x, 6, groups)
    ref_d2, ref_idx = reference_knn(x, groups, 6)
    np.testing.assert_array_equal(idx[::7].numpy(), ref_idx[::7])  # exactly the exact answer there
    np.testing.assert_allclose(d2[::7].numpy(), ref_d2[::7], rtol=1e-10, atol=1e-12)
    assert not (groups[idx] == groups[:, None]).any()


def test_knn_search_matches_the_reference():
    x, groups = clustered(m=500, seed=5)
    d2, idx = knn_search(x, x, 6, groups, groups)
    ref_d2, ref_idx = reference_knn(x, groups, 6)
    np.testing.assert_allclose(d2.numpy(), ref_d2, rtol=1e-10, atol=1e-12)
    assert knn_recall(idx, torch.from_numpy(ref_idx)) == 1.0


@pytest.mark.parametrize("contiguous", [True, False])
def test_knn_search_group_and_block_slices_equal_the_dense_masks(contiguous, monkeypatch):
    """The search's fast paths (own-group exclusion by slices where groups are contiguous runs; a
    column view for a contiguous block) give the same bits as the dense mask and the column copy,
    and the search still matches the NumPy reference; non-contiguous groups take the dense path."""
    import rgbdpose.embedding.knn as knn_mod

    x, groups = clustered(m=900, seed=9, group_size=45)
    blocks = (groups >= 10).long()  # images 0-9 and 10-19: two contiguous blocks, as two videos
    if not contiguous:
        perm = torch.randperm(900, generator=torch.Generator().manual_seed(1))
        x, groups, blocks = x[perm], groups[perm], blocks[perm]
    assert (knn_mod._group_spans(groups) is None) == (not contiguous)
    assert isinstance(knn_mod._as_range(torch.nonzero(blocks == 0).flatten()), slice) == contiguous
    fast = knn_search(x, x, 7, groups, groups, database_blocks=blocks, chunk_elements=900 * 64)
    monkeypatch.setattr(knn_mod, "_group_spans", lambda g: None)
    monkeypatch.setattr(knn_mod, "_as_range", lambda cols: cols)
    dense = knn_search(x, x, 7, groups, groups, database_blocks=blocks, chunk_elements=900 * 64)
    (d_f, i_f), b_f = fast
    (d_d, i_d), b_d = dense
    assert torch.equal(d_f, d_d) and torch.equal(i_f, i_d)
    for label in b_d.index:
        for field in ("sq_dist", "index", "search_dist", "complete"):
            assert torch.equal(getattr(b_f, field)[label], getattr(b_d, field)[label]), (label, field)
    ref_d2, ref_idx = reference_knn(x, groups, 7)
    np.testing.assert_allclose(d_f.numpy(), ref_d2, rtol=1e-10, atol=1e-12)
    assert knn_recall(i_f, torch.from_numpy(ref_idx)) == 1.0


def test_knn_recall_known_answer():
    found = torch.tensor([[1, 2], [3, 4]])
    exact = torch.tensor([[2, 9], [4, 3]])
    assert knn_recall(found, exact) == pytest.approx(0.75)
    with pytest.raises(ValueError, match="shape"):
        knn_recall(found, exact[:1])


@needs_faiss
def test_approximate_knn_bad_input():
    x, groups = clustered(m=100)
    with pytest.raises(ValueError, match="n_neighbors"):
        approximate_knn(x, 61, groups)  # 100 rows, groups of 40: at most 60 are eligible
    with pytest.raises(ValueError, match="n_neighbors"):
        approximate_knn(x[:5], 5)
    with pytest.raises(ValueError, match="groups"):
        approximate_knn(x, 5, groups[:10])
    with pytest.raises(ValueError, match="floating"):
        approximate_knn(torch.ones(10, 3, dtype=torch.long), 2)
    with pytest.raises(ValueError, match="hnsw_m"):
        approximate_knn(x, 5, hnsw_m=0)


def test_missing_faiss_is_one_clear_line(monkeypatch):
    x, groups = clustered(m=100)
    monkeypatch.setitem(sys.modules, "faiss", None)  # import faiss now raises ImportError
    with pytest.raises(ImportError) as e:
        approximate_knn(x, 5, groups)
    assert str(e.value) == FAISS_MISSING and "\n" not in FAISS_MISSING
    feats, locs = x.view(10, 10, 24), torch.rand(10, 10, 2, dtype=torch.float64)
    valid = torch.ones(10, 10, dtype=torch.bool)
    local_feature_graph(feats, locs, valid, sigma_x=0.3, n_neighbors=4)  # exact: no faiss needed


@needs_faiss
def test_graph_with_approximate_knn():
    g = torch.Generator().manual_seed(0)
    # Small graph (42 nodes): the approximate graph is the exact graph.
    feats = torch.randn(6, 7, 5, generator=g, dtype=torch.float64)
    locs = torch.rand(6, 7, 2, generator=g, dtype=torch.float64)
    valid = torch.ones(6, 7, dtype=torch.bool)
    valid[0, -2:] = False
    kw = dict(sigma_x=0.3, sigma_f="median", n_neighbors=4)
    exact = local_feature_graph(feats, locs, valid, **kw)
    approx = local_feature_graph(feats, locs, valid, knn="approx", **kw)
    torch.testing.assert_close(approx.to_dense(), exact.to_dense(), rtol=1e-12, atol=1e-12)
    # Larger graph: nearly all edges agree.
    x, _ = clustered(m=3000, f=12, seed=6)
    feats, locs = x.view(100, 30, 12), torch.rand(100, 30, 2, generator=g, dtype=torch.float64)
    valid = torch.ones(100, 30, dtype=torch.bool)
    e = local_feature_graph(feats, locs, valid, **kw)
    a = local_feature_graph(feats, locs, valid, knn="approx", **kw)
    key = lambda t: set(map(tuple, t.indices().T.tolist()))  # noqa: E731
    ke, ka = key(e), key(a)
    assert len(ke & ka) / len(ke) > 0.98
    with pytest.raises(ValueError, match="knn"):
        local_feature_graph(feats, locs, valid, knn="annoy", **kw)


@needs_faiss
@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_approximate_knn_and_the_graph_on_cuda():
    x, groups = clustered(m=3000, seed=8)
    d2, idx = approximate_knn(x.cuda(), 10, groups.cuda(), seed=1)
    assert idx.device.type == "cuda" and d2.device.type == "cuda"
    _, ref_idx = reference_knn(x, groups, 10)
    assert knn_recall(idx.cpu(), torch.from_numpy(ref_idx)) >= 0.98
    assert not (groups[idx.cpu()] == groups[:, None]).any()
    # On CUDA the graph's knn=approx is the exact torch search.
    feats, locs = x.view(100, 30, 24).cuda(), torch.rand(100, 30, 2, dtype=torch.float64).cuda()
    valid = torch.ones(100, 30, dtype=torch.bool, device="cuda")
    kw = dict(sigma_x=0.3, n_neighbors=4)
    e = local_feature_graph(feats, locs, valid, **kw)
    a = local_feature_graph(feats, locs, valid, knn="approx", **kw)
    torch.testing.assert_close(a.to_dense(), e.to_dense())


def test_block_neighbours_are_the_searches_of_the_blocks():
    """One search with database blocks (a held-out fold per image) answers the folds' own searches:
    a fold's graph among its nodes, its held-out nodes' neighbours among them, against the NumPy
    reference; the whole set's answer is unchanged."""
    x, groups = clustered(m=600, seed=7)
    blocks = groups % 3  # the fold of each node's image
    blocks[groups == 14] = 9  # a block of one image: its own nodes have no eligible neighbour in it
    (d2, idx), bn = knn_search(x, x, 6, groups, groups, database_blocks=blocks)
    plain = knn_search(x, x, 6, groups, groups)
    assert torch.equal(d2, plain[0]) and torch.equal(idx, plain[1])
    for labels in ([1], [0, 2]):
        keep = torch.isin(blocks, torch.tensor(labels))
        rows, others = torch.nonzero(keep).flatten(), torch.nonzero(~keep).flatten()
        ref_d2, ref_idx = reference_knn(x[keep], groups[keep], 6)
        got_d2, got_idx = bn.among(rows, labels, 6)
        np.testing.assert_array_equal(got_idx.numpy(), ref_idx)
        np.testing.assert_allclose(got_d2.numpy(), ref_d2, rtol=1e-10, atol=1e-12)
        oos = cdist(x[~keep].numpy(), x[keep].numpy(), "sqeuclidean")
        got_d2, got_idx = bn.among(others, labels, 6)
        np.testing.assert_array_equal(got_idx.numpy(), np.argsort(oos, axis=1, kind="stable")[:, :6])
        np.testing.assert_allclose(got_d2.numpy(), np.sort(oos, axis=1)[:, :6], rtol=1e-10, atol=1e-12)
    one = torch.nonzero(blocks == 9).flatten()
    assert bn.among(one, [9], 6) is None  # too few eligible rows in the block
    assert bn.among(torch.arange(10), [9], 6) is not None  # other images' rows have 40 there
    assert bn.among(torch.arange(10), [5], 6) is None  # a block never searched
    assert bn.among(torch.arange(10), [1], 7) is None  # more neighbours than kept
    with pytest.raises(ValueError, match="database_blocks"):
        knn_search(x, x, 6, groups, groups, database_blocks=blocks[:10])


@pytest.mark.parametrize("rows", [26, 310, 700])
def test_search_distances_are_cdists_before_its_root(rows):
    """The search ranks by squared distances from the product torch.cdist uses: their roots are
    cdist's distances bit for bit, so the search keeps cdist's order (the root is monotone)."""
    from rgbdpose.embedding.knn import _augmented, _search_sq_dist

    g = torch.Generator().manual_seed(rows)
    db = torch.randn(1500, 204, generator=g)
    q = torch.randn(rows, 204, generator=g)
    q[:3] = db[:3]  # a zero distance, clamped as cdist clamps it
    d2 = _search_sq_dist(q, _augmented(db, database_side=True))
    assert (d2 >= 0).all()
    assert torch.equal(d2.sqrt(), torch.cdist(q, db))
    # and the exact search's neighbours are the reference's (scipy, float64)
    ref = np.argsort(cdist(q.double().numpy(), db.double().numpy(), "sqeuclidean"), axis=1, kind="stable")[:, :7]
    _, ind = knn_search(q, db, 7)
    assert (ind.numpy() == ref).mean() > 0.999


@pytest.mark.parametrize("n", [1024, 1500, 4099, 13_500])
@pytest.mark.parametrize("k", [1, 10, 40])
def test_smallest_k_equals_topk_on_distinct_values(n, k):
    """The segmented selection returns torch.topk's values and, with no ties, its indices."""
    from rgbdpose.embedding.knn import smallest_k

    g = torch.Generator().manual_seed(n + k)
    d = torch.rand(37, n, generator=g) ** 3  # skewed, as squared distances are
    d[:5, : n // 3] = float("inf")  # an excluded group, as the search's own-image columns
    v, i = smallest_k(d, k)
    rv, ri = torch.topk(d, k, dim=1, largest=False)
    assert torch.equal(v, rv)
    assert torch.equal(i, ri)


def test_smallest_k_picks_topks_entries_under_ties_and_on_column_views():
    """Under heavy ties the values and the entries, in their order, are topk's (a row with a tie
    is topk's own choice), and so where one row ties and the next does not; a column slice of a
    wider block (the per-block search) gives what its copy gives."""
    from rgbdpose.embedding.knn import smallest_k

    g = torch.Generator().manual_seed(3)
    d = torch.randint(0, 40, (64, 5003), generator=g).float()  # heavy ties at every value
    d[::2] = torch.rand(32, 5003, generator=g)  # and rows without ties between them
    d[::4, 9] = d[::4, 4000] = -1.0  # some tied inside the k smallest, not at their boundary
    v, i = smallest_k(d, 12)
    rv, ri = torch.topk(d, 12, dim=1, largest=False)
    assert torch.equal(v, rv)
    assert torch.equal(i, ri)
    wide = torch.rand(50, 9000, generator=g)
    view = wide[:, 2500:7600]
    assert not view.is_contiguous()
    for a, b in zip(smallest_k(view, 10), smallest_k(view.contiguous(), 10)):
        assert torch.equal(a, b)


@pytest.mark.parametrize("ties", [False, True])
def test_knn_search_segmented_selection_gives_the_plain_topk_bits(ties):
    """On a graph above the plain-topk width, the search, its block lists and the merge of the
    blocks into the full list give the bits of torch.topk on the whole distance block followed by
    the exact re-sort (the search before the segmented selection), also where many search
    distances tie exactly (small integer features)."""
    import rgbdpose.embedding.knn as knn_mod

    x, groups = clustered(m=6000, seed=11, group_size=30)  # blocks of about 1 800 columns: segmented
    if ties:
        x = x.round()
    blocks = (groups % 3).long()  # three interleaved blocks: index_select columns
    blocks[groups < 40] = 3  # and a contiguous one
    (d, i), bn = knn_search(x, x, 9, groups, groups, database_blocks=blocks, chunk_elements=1 << 26)  # one chunk
    xs = x.float()
    d2 = knn_mod._search_sq_dist(xs, knn_mod._augmented(xs, database_side=True))
    d2[groups[:, None] == groups[None, :]] = float("inf")
    ref = knn_mod._exact_sorted(x, x, torch.topk(d2, 9, dim=1, largest=False).indices)
    assert torch.equal(d, ref[0]) and torch.equal(i, ref[1])
    for label in bn.index:
        cols = torch.nonzero(blocks == label).flatten()
        dist, j = torch.topk(d2[:, cols], 9, dim=1, largest=False)
        bv, bi, order = knn_mod._exact_sorted(x, x, cols[j], return_order=True)
        assert torch.equal(bn.sq_dist[label], bv) and torch.equal(bn.index[label], bi)
        assert torch.equal(bn.search_dist[label], dist.gather(1, order))
    ref_d2, ref_idx = reference_knn(x, groups, 9)
    np.testing.assert_allclose(d.numpy(), ref_d2, rtol=1e-10, atol=1e-12)
    if not ties:
        assert knn_recall(i, torch.from_numpy(ref_idx)) == 1.0
