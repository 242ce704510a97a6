"""The differentiable dHOG eigenmap against GlobalEmbedding and laplacian_eigenmaps, and its gradient."""

import pytest
import torch

from rgbdpose.embedding import GlobalEmbedding, laplacian_eigenmaps
from rgbdpose.embedding.dense_eigenmap import (dense_eigenmap, image_affinity, median_distance,
                                               weighted_mean_out_of_sample)
from rgbdpose.kernels import median_heuristic


@pytest.mark.parametrize("prior,neighbors", [(False, None), (True, 5)])
def test_matches_global_embedding(prior, neighbors):
    g = torch.Generator().manual_seed(1)
    x, xt = torch.randn(30, 7, generator=g, dtype=torch.float64), torch.randn(4, 7, generator=g, dtype=torch.float64)
    poses = torch.rand(30, generator=g, dtype=torch.float64) * 360
    ge = GlobalEmbedding(n_components=5, pose_prior=prior, oos_neighbors=neighbors).fit(x, poses)
    sig = median_distance(x)
    assert float(sig) == pytest.approx(ge.sigma_, rel=1e-12)
    y, lam = dense_eigenmap(image_affinity(x, sig, poses if prior else None), 5)
    torch.testing.assert_close(y, ge.embedding_)
    torch.testing.assert_close(lam, ge.eigenvalues_)
    torch.testing.assert_close(weighted_mean_out_of_sample(xt, x, y, sig, neighbors), ge.transform(xt))


def test_matches_laplacian_eigenmaps_and_the_median_heuristic():
    x = torch.randn(20, 4, dtype=torch.float64)
    w = image_affinity(x, 1.3)
    torch.testing.assert_close(dense_eigenmap(w, 3)[0], laplacian_eigenmaps(w, 3, solver="eigh"))
    assert float(median_distance(x)) == pytest.approx(float(median_heuristic(x)), rel=1e-12)


def test_gradcheck_of_a_subspace_function():
    """Distances between embedded rows depend on the kept subspace only: exact gradient."""
    x = torch.randn(10, 3, dtype=torch.float64, requires_grad=True)
    s = torch.tensor(1.1, dtype=torch.float64, requires_grad=True)
    xt = torch.randn(3, 3, dtype=torch.float64)

    def f(x, s):
        y, lam = dense_eigenmap(image_affinity(x, s), 3)
        z = weighted_mean_out_of_sample(xt, x, y, s)
        return torch.cdist(z, y), lam

    assert torch.autograd.gradcheck(f, (x, s))


def test_bad_input():
    with pytest.raises(ValueError, match="n_components"):
        dense_eigenmap(image_affinity(torch.randn(5, 2, dtype=torch.float64), 1.0), 5)
    with pytest.raises(ValueError, match="backward"):
        dense_eigenmap(image_affinity(torch.randn(5, 2, dtype=torch.float64), 1.0), 2, backward="svd")
    with pytest.raises(ValueError, match=r"shape \(n, D\)"):
        image_affinity(torch.randn(5), 1.0)
