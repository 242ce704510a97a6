"""Shared test set-up (seeded, single-threaded-friendly, CPU by default) and the fixtures several test
modules use: synthetic descriptors whose geometry encodes the pose, and a tiny rendered turntable set."""

import math
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from rgbdpose.data import TurntableSettings, ensure_turntable
from rgbdpose.embedding.category import CategoryEmbedding
from rgbdpose.embedding.settings import EmbeddingSettings
from rgbdpose.features.descriptors import FeatureSet
from rgbdpose.kernels.settings import KernelSettings

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="module")
def one_thread():
    """One intra-op thread for a module of tiny matrices (n <= a few hundred): on a loaded 2-core
    machine two threads only spin against each other (300 Adam steps went from 0.4 s to 5 s);
    the caller's setting comes back afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield


def pytest_collection_modifyitems(config, items):
    skip_cuda = pytest.mark.skip(reason="needs a CUDA device; torch.cuda.is_available() is False")
    if not torch.cuda.is_available():
        for item in items:
            if "cuda" in item.keywords:
                item.add_marker(skip_cuda)


# The synthetic descriptors are unit vectors on a small graph: the median feature bandwidth and
# the 20-neighbour dHOG map suit them (the run's defaults are tuned for real crops)
_EMB = dict(gb_dim=8, dhog_dim=6, n_neighbors=6, spatial_bandwidth=0.2, feature_bandwidth="median", dhog_oos_neighbors=20)
#: The mechanism tests below use cosine-normalised kernels (unit diagonal: λ relative = λ), with the
#: exact set kernel, which exists at every visual bandwidth (the run default, rff, at one only).
_COSINE = KernelSettings(normalize="cosine", set_kernel="exact")


def _synthetic(poses, videos, seed, K=10, F=16, D=24, noise=0.05):
    """Local features and locations rotate with the pose; the global descriptor too."""
    g = torch.Generator().manual_seed(1234)  # the same "object" for every split
    phase = torch.rand(K, generator=g) * 2 * math.pi
    proj_f = torch.randn(4, F, generator=g, dtype=torch.float64)
    proj_d = torch.randn(4, D, generator=g, dtype=torch.float64)
    gn = torch.Generator().manual_seed(seed)
    th = torch.as_tensor(poses, dtype=torch.float64)[:, None] * math.pi / 180
    a = th + phase[None].double()
    loc = torch.stack([0.5 + 0.3 * torch.cos(a), 0.5 + 0.2 * torch.sin(a)], -1)
    basis = torch.stack([torch.cos(a), torch.sin(a), torch.cos(phase.double()).expand_as(a), torch.sin(phase.double()).expand_as(a)], -1)
    gb = basis @ proj_f + noise * torch.randn(*a.shape, F, generator=gn, dtype=torch.float64)
    gb = gb / gb.norm(dim=-1, keepdim=True)
    t = th[:, 0]
    gd = torch.stack([torch.cos(t), torch.sin(t), torch.cos(2 * t), torch.sin(2 * t)], -1) @ proj_d
    gd = gd + noise * torch.randn(gd.shape, generator=gn, dtype=torch.float64)
    n = len(poses)
    valid = torch.ones(n, K, dtype=torch.bool)
    valid[::7, -2:] = False  # some padded rows
    gb[~valid] = 0
    return FeatureSet(
        keypoints=loc.float(), valid=valid, gb=gb.float(), dhog=gd.float(),
        poses=torch.as_tensor(poses, dtype=torch.float64), videos=torch.as_tensor(videos),
        categories=["obj"] * n, instances=["obj_1"] * n, paths=[f"obj_{i}" for i in range(n)],
    )


@pytest.fixture(scope="session")
def synthetic():
    """``synthetic(poses, videos, seed)``: a FeatureSet whose local and global descriptors rotate with the pose."""
    return _synthetic


@pytest.fixture(scope="session")
def emb_kwargs():
    """EmbeddingSettings keywords that suit the synthetic descriptors (a fresh dict per use)."""
    return dict(_EMB)


@pytest.fixture(scope="session")
def cosine():
    """Cosine-normalised kernel settings (unit diagonal: a relative λ is the λ)."""
    return _COSINE


@pytest.fixture(scope="session")
def synthetic_split():
    """``(train, test, embedding)``: two training elevations (videos 1, 4), a test one (video 2), and
    the category embedding fitted on the training part."""
    p = np.arange(0, 360, 10.0)
    train = FeatureSet.cat([_synthetic(p, [1] * len(p), 0), _synthetic(p + 3, [4] * len(p), 1)])
    test = _synthetic(p + 5, [2] * len(p), 2)
    return train, test, CategoryEmbedding(EmbeddingSettings(**_EMB)).fit(train)


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory):
    """A tiny rendered turntable set (2 categories x 1 instance x 6 views), rendered once per session."""
    cache = tmp_path_factory.mktemp("turntable")
    settings = TurntableSettings(categories=("coffee_mug", "ball"), instances_per_category=1, views_per_video=6)
    return Path(ensure_turntable(cache, settings, workers=1, progress=False))
