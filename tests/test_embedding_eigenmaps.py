"""Tests of rgbdpose.embedding.eigenmaps against sklearn / scipy references."""

import warnings
from unittest import mock

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse.linalg
import torch
from sklearn.manifold import spectral_embedding

from rgbdpose.embedding.eigenmaps import DisconnectedGraphWarning, laplacian_eigenmaps


def knn_rbf_graph(n, seed=0, k=8, aspect=(1.0, 2.7), dense=True):
    """Symmetric kNN-RBF affinity on random points in a rectangle (distinct low eigenvalues)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(size=(n, 2)) * np.array(aspect)
    d2 = ((x[:, None] - x[None]) ** 2).sum(-1)
    sig2 = np.median(np.sort(d2, 1)[:, 1 : k + 1])
    w = np.exp(-d2 / (2 * sig2))
    np.fill_diagonal(w, 0.0)
    nbr = np.argsort(d2, 1)[:, 1 : k + 1]
    keep = np.zeros_like(w, dtype=bool)
    keep[np.arange(n)[:, None], nbr] = True
    keep |= keep.T
    a = np.where(keep, w, 0.0)
    return torch.from_numpy(a)


def principal_angle_max(a, b):
    return float(np.max(scipy.linalg.subspace_angles(np.asarray(a), np.asarray(b))))


def degree(a):
    return a.sum(1)


def assert_columns_up_to_sign(y, ref, atol):
    y, ref = np.asarray(y), np.asarray(ref)
    for j in range(y.shape[1]):
        s = np.sign(np.dot(y[:, j], ref[:, j]))
        np.testing.assert_allclose(s * y[:, j], ref[:, j], atol=atol)


def test_matches_sklearn_spectral_embedding_dense():
    a = knn_rbf_graph(150, seed=1)
    y, ev = laplacian_eigenmaps(a, 5, solver="eigh", return_eigenvalues=True)
    ref = spectral_embedding(a.numpy(), n_components=5, norm_laplacian=True, drop_first=True, random_state=0)
    assert y.shape == (150, 5) and y.dtype == torch.float64
    assert principal_angle_max(y, ref) < 1e-6
    gaps = np.diff(ev.numpy())
    assert gaps.min() > 1e-3 * ev.numpy().max()  # clear eigengap: columns must agree
    assert_columns_up_to_sign(y, ref, atol=1e-6 * np.abs(ref).max())


def test_orthonormal_in_degree_metric_and_sign_convention():
    a = knn_rbf_graph(120, seed=2)
    y = laplacian_eigenmaps(a, 6, solver="eigh")
    d = degree(a)
    gram = y.T @ (d[:, None] * y)
    torch.testing.assert_close(gram, torch.eye(6, dtype=torch.float64), atol=1e-10, rtol=0)
    idx = y.abs().argmax(0)
    assert (y[idx, torch.arange(6)] > 0).all()


def test_first_eigenvector_constant_on_connected_graph():
    a = knn_rbf_graph(100, seed=3)
    y, ev = laplacian_eigenmaps(a, 3, solver="eigh", drop_first=False, return_eigenvalues=True)
    assert y.shape == (100, 4)
    const = torch.full((100,), 1.0 / degree(a).sum().sqrt().item(), dtype=torch.float64)
    torch.testing.assert_close(y[:, 0], const, atol=1e-10, rtol=0)
    assert abs(ev[0].item()) < 1e-10


@pytest.mark.parametrize("layout", ["coo", "csr"])
def test_sparse_input_equals_dense(layout):
    a = knn_rbf_graph(90, seed=4)
    sp = a.to_sparse() if layout == "coo" else a.to_sparse_csr()
    torch.testing.assert_close(laplacian_eigenmaps(sp, 4, solver="eigh"), laplacian_eigenmaps(a, 4, solver="eigh"))


def test_eigh_and_eigsh_agree_on_a_few_thousand_nodes():
    a = knn_rbf_graph(1500, seed=5, k=10)
    sp = a.to_sparse()
    y1, ev1 = laplacian_eigenmaps(a, 5, solver="eigh", return_eigenvalues=True)
    y2, ev2 = laplacian_eigenmaps(sp, 5, solver="eigsh", tol=1e-10, return_eigenvalues=True)
    torch.testing.assert_close(ev1, ev2, atol=1e-8, rtol=0)
    assert principal_angle_max(y1, y2) < 1e-4
    assert_columns_up_to_sign(y1, y2, atol=1e-4 * y1.abs().max().item())


def test_single_precision_eigsh_matches_dense_double_and_calls_single_arpack():
    """precision="single" hands ARPACK a float32 matrix (its ssaupd path) and still gives the dense
    float64 eigenpairs to single precision's accuracy; the result comes back in the input dtype."""
    a = knn_rbf_graph(1500, seed=5, k=10)
    y1, ev1 = laplacian_eigenmaps(a, 5, solver="eigh", return_eigenvalues=True)
    seen = []
    real = scipy.sparse.linalg.eigsh

    def spy(mat, *args, **kw):
        seen.append((mat.dtype, kw["v0"].dtype))
        return real(mat, *args, **kw)

    with mock.patch.object(scipy.sparse.linalg, "eigsh", spy):
        y2, ev2 = laplacian_eigenmaps(a.to_sparse(), 5, solver="eigsh", precision="single", return_eigenvalues=True)
    assert seen == [(np.float32, np.float32)]
    assert y2.dtype == ev2.dtype == torch.float64
    torch.testing.assert_close(ev1, ev2, atol=1e-5, rtol=0)
    assert principal_angle_max(y1, y2) < 1e-2
    assert_columns_up_to_sign(y1, y2, atol=1e-2 * y1.abs().max().item())
    # double precision is the default and unchanged by the option's existence
    y3 = laplacian_eigenmaps(a.to_sparse(), 5, solver="eigsh", seed=0)
    y4 = laplacian_eigenmaps(a.to_sparse(), 5, solver="eigsh", seed=0, precision="double")
    assert torch.equal(y3, y4)


def test_single_precision_lobpcg_agrees_with_dense():
    a = knn_rbf_graph(400, seed=6)
    y1, ev1 = laplacian_eigenmaps(a, 3, solver="eigh", return_eigenvalues=True)
    y2, ev2 = laplacian_eigenmaps(a.to_sparse(), 3, solver="lobpcg", tol=1e-5, precision="single",
                                  return_eigenvalues=True)
    torch.testing.assert_close(ev1, ev2, atol=1e-4, rtol=0)
    assert principal_angle_max(y1, y2) < 2e-2


def test_eigh_and_lobpcg_agree():
    a = knn_rbf_graph(400, seed=6)
    y1, ev1 = laplacian_eigenmaps(a, 3, solver="eigh", return_eigenvalues=True)
    y2, ev2 = laplacian_eigenmaps(a.to_sparse(), 3, solver="lobpcg", tol=1e-9, return_eigenvalues=True)
    torch.testing.assert_close(ev1, ev2, atol=1e-6, rtol=0)
    assert principal_angle_max(y1, y2) < 1e-3


def test_auto_switches_at_dense_max_nodes_and_agrees():
    n = 600
    a = knn_rbf_graph(n, seed=7).to_sparse()
    calls = []
    real = scipy.sparse.linalg.eigsh

    def spy(*args, **kw):
        calls.append(1)
        return real(*args, **kw)

    with mock.patch.object(scipy.sparse.linalg, "eigsh", spy):
        y_dense = laplacian_eigenmaps(a, 4, solver="auto", dense_max_nodes=n)
        assert calls == []
        y_iter = laplacian_eigenmaps(a, 4, solver="auto", dense_max_nodes=n - 1, tol=1e-10)
        assert calls == [1]
    assert principal_angle_max(y_dense, y_iter) < 1e-5
    assert_columns_up_to_sign(y_dense, y_iter, atol=1e-5 * y_dense.abs().max().item())


def test_deterministic_across_runs():
    a = knn_rbf_graph(500, seed=8).to_sparse()
    y1 = laplacian_eigenmaps(a, 4, solver="eigsh", seed=3)
    y2 = laplacian_eigenmaps(a, 4, solver="eigsh", seed=3)
    assert torch.equal(y1, y2)


def test_gradients_finite_through_eigh_and_gradcheck():
    # A weighted path graph has a simple, well-separated spectrum.
    torch.manual_seed(0)
    n = 8
    w = (torch.rand(n - 1, dtype=torch.float64) + 0.5).requires_grad_(True)

    def embed(w):
        a = torch.zeros(n, n, dtype=torch.float64)
        i = torch.arange(n - 1)
        a = a.index_put((i, i + 1), w).index_put((i + 1, i), w)
        y = laplacian_eigenmaps(a, 2, solver="eigh", check_connected=False)
        return y @ y.T  # sign-invariant

    out = embed(w)
    out.square().sum().backward()
    assert torch.isfinite(w.grad).all() and w.grad.abs().sum() > 0
    assert torch.autograd.gradcheck(embed, (w.detach().requires_grad_(True),), eps=1e-6, atol=1e-5)


def test_disconnected_graph_warns():
    a = knn_rbf_graph(40, seed=9)
    b = torch.block_diag(a, a)
    with pytest.warns(DisconnectedGraphWarning, match="2 connected components"):
        laplacian_eigenmaps(b, 2, solver="eigh")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        laplacian_eigenmaps(a, 2, solver="eigh")


@pytest.mark.parametrize(
    "bad, err, match",
    [
        (torch.ones(3, 4, dtype=torch.float64), ValueError, "square"),
        (torch.tensor([[0.0, -1.0], [-1.0, 0.0]], dtype=torch.float64), ValueError, "non-negative"),
        (torch.tensor([[0.0, float("nan")], [float("nan"), 0.0]], dtype=torch.float64), ValueError, "finite"),
        (torch.tensor([[0.0, 1.0, 0.0], [0.5, 0.0, 1.0], [0.0, 1.0, 0.0]], dtype=torch.float64), ValueError, "symmetric"),
        (torch.ones(3, 3, dtype=torch.int64), TypeError, "floating"),
        ([[0.0, 1.0], [1.0, 0.0]], TypeError, "torch.Tensor"),
    ],
)
def test_bad_affinity_raises(bad, err, match):
    with pytest.raises(err, match=match):
        laplacian_eigenmaps(bad, 1, solver="eigh")


def test_bad_sparse_and_settings_raise():
    a = knn_rbf_graph(30, seed=10)
    neg = (-a).to_sparse()
    with pytest.raises(ValueError, match="non-negative"):
        laplacian_eigenmaps(neg, 2)
    with pytest.raises(ValueError, match="n_components"):
        laplacian_eigenmaps(a, 30)
    with pytest.raises(ValueError, match="n_components"):
        laplacian_eigenmaps(a, 0)
    with pytest.raises(ValueError, match="solver"):
        laplacian_eigenmaps(a, 2, solver="arpack")
    with pytest.raises(ValueError, match="precision"):
        laplacian_eigenmaps(a, 2, precision="half")
    iso = a.clone()
    iso[0, :] = 0
    iso[:, 0] = 0
    with pytest.raises(ValueError, match="isolated"):
        laplacian_eigenmaps(iso, 2)


@pytest.mark.parametrize("pattern", ["symmetric", "asymmetric"])
def test_sparse_asymmetry_is_that_of_the_coalesced_difference(pattern):
    """The sort-based asymmetry of check_affinity equals max |A - A^T| from coalescing A - A^T."""
    from rgbdpose.embedding.eigenmaps import _sparse_asymmetry

    g = torch.Generator().manual_seed(3)
    n = 400
    r = torch.randint(0, n, (3000,), generator=g)
    c = torch.randint(0, n, (3000,), generator=g)
    v = torch.rand(3000, generator=g, dtype=torch.float64)
    if pattern == "symmetric":  # same pattern both ways, values off by up to 1e-3
        idx = torch.stack([torch.cat([r, c]), torch.cat([c, r])])
        vals = torch.cat([v, v + 1e-3 * torch.rand(3000, generator=g, dtype=torch.float64)])
    else:
        idx, vals = torch.stack([r, c]), v
    a = torch.sparse_coo_tensor(idx, vals, (n, n)).coalesce()
    ref = (a - a.t()).coalesce().values().abs().max()
    assert float(_sparse_asymmetry(a)) == float(ref)
    assert float(ref) > 0
