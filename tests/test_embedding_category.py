"""CategoryEmbedding's dimensions: explicit numbers, and ``"auto"`` capped by the category's size."""

import warnings

import pytest
import torch

from rgbdpose.embedding.category import CategoryEmbedding
from rgbdpose.embedding.settings import EmbeddingSettings
from rgbdpose.features.descriptors import FeatureSet

SMALL = dict(n_neighbors=3, spatial_bandwidth=0.2)


def features(n: int, k: int, seed: int = 0) -> FeatureSet:
    """``n`` images of ``k`` random local features (every one valid) and random dHOGs."""
    g = torch.Generator().manual_seed(seed)
    return FeatureSet(
        keypoints=torch.rand(n, k, 2, generator=g),
        valid=torch.ones(n, k, dtype=torch.bool),
        gb=torch.rand(n, k, 12, generator=g, dtype=torch.float64),
        dhog=torch.rand(n, 20, generator=g, dtype=torch.float64),
        poses=torch.arange(n, dtype=torch.float64) * (360.0 / n),
        videos=torch.tensor([1, 4] * (n // 2) + [1] * (n % 2)),
        categories=["cup"] * n, instances=["cup_1"] * n, paths=[f"cup_{i}" for i in range(n)],
    )


def test_auto_caps_at_the_category_size_with_one_warning_line():
    train = features(6, 10)  # 6 images, 60 local features: neither 75 nor 100 fits
    with pytest.warns(UserWarning) as rec:
        emb = CategoryEmbedding(EmbeddingSettings(gb_dim="auto", dhog_dim="auto", **SMALL)).fit(train)
    assert len(rec) == 1
    msg = str(rec[0].message)
    assert "\n" not in msg and "cup" in msg
    assert "dhog_dim=5 (not the paper's 75)" in msg and "gb_dim=58 (not the paper's 100)" in msg
    assert (emb.gb_dim_, emb.dhog_dim_) == (58, 5)
    Y, Z = emb.transform(features(2, 10, seed=1))
    assert Y.shape == (2, 10, 58) and Z.shape == (2, 5)
    back = CategoryEmbedding.from_state(emb.to_state())
    assert (back.settings.gb_dim, back.settings.dhog_dim, back.gb_dim_, back.dhog_dim_) == ("auto", "auto", 58, 5)


def test_auto_is_the_papers_dimension_when_it_fits():
    train = features(80, 3)  # 80 images, 240 local features
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning: nothing was capped
        emb = CategoryEmbedding(EmbeddingSettings(gb_dim="auto", dhog_dim="auto", **SMALL)).fit(train)
    assert (emb.gb_dim_, emb.dhog_dim_) == (100, 75)
    assert emb.train_embeddings()[1].shape == (80, 75)


def test_explicit_dimensions_that_do_not_fit_are_errors():
    train = features(6, 10)
    with pytest.raises(ValueError, match=r"embedding.dhog_dim=6 must be smaller than the number of training images \(6\)"):
        CategoryEmbedding(EmbeddingSettings(gb_dim=8, dhog_dim=6, **SMALL)).fit(train)
    with pytest.raises(ValueError, match=r"embedding.gb_dim=59 .* valid local features \(60\).*auto"):
        CategoryEmbedding(EmbeddingSettings(gb_dim=59, dhog_dim=3, **SMALL)).fit(train)
    with pytest.raises(ValueError, match="embedding.gb_dim must be 'auto' or a positive integer, got 'big'"):
        CategoryEmbedding(EmbeddingSettings(gb_dim="big", dhog_dim=3, **SMALL)).fit(train)
    emb = CategoryEmbedding(EmbeddingSettings(gb_dim=58, dhog_dim=5, **SMALL)).fit(train)  # the largest that fit
    assert (emb.gb_dim_, emb.dhog_dim_) == (58, 5)


def test_solver_precision_reaches_arpack_and_keeps_the_embedding():
    """embedding.solver_precision=single hands ARPACK a float32 matrix for the local graph (solver
    eigsh) and gives the double-precision embedding back to single precision's accuracy."""
    from unittest import mock

    import scipy.linalg
    import scipy.sparse.linalg

    train = features(40, 10)
    real, seen = scipy.sparse.linalg.eigsh, []

    def spy(mat, *args, **kw):
        seen.append(mat.dtype)
        return real(mat, *args, **kw)

    out = {}
    for precision in ("double", "single"):
        s = EmbeddingSettings(gb_dim=5, dhog_dim=4, solver="eigsh", solver_precision=precision, **SMALL)
        with mock.patch.object(scipy.sparse.linalg, "eigsh", spy):
            out[precision] = CategoryEmbedding(s).fit(train).local_.embedding_
    assert [str(d) for d in seen] == ["float64", "float64", "float32", "float32"]  # local and dHOG graphs
    angle = scipy.linalg.subspace_angles(out["double"].numpy(), out["single"].numpy()).max()
    assert angle < 1e-2
