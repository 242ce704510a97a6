"""Held-out schemes and the eigendecomposition λ path, against direct ridge solves."""

import pytest
import torch

from rgbdpose.regression.heldout.schemes import LeaveGroupsOut, LeaveOneOut, heldout_scheme

from rgbdpose.regression import grouped_heldout_residuals, loo_residuals
from rgbdpose.regression.heldout.paths import (
    heldout_groups,
    loo_path_predictions,
    path_angular_error,
    ridge_path_predictions,
)
from rgbdpose.regression.weighting.learned import LearningOptions, learn_hyperparameters


def _kernel(n=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 3, generator=g, dtype=torch.float64)
    K = torch.exp(-torch.cdist(x, x).square() / 2)
    V = torch.randn(n, 2, generator=g, dtype=torch.float64)
    return x, K, V


@pytest.mark.parametrize("groups", [None, torch.tensor([1] * 12 + [4] * 12), torch.arange(24) % 3])
def test_path_equals_one_solve_per_alpha(groups):
    _, K, V = _kernel()
    alphas = [1e-3, 1e-2, 0.3, 2.0]
    path = loo_path_predictions(K, V, alphas) if groups is None else ridge_path_predictions(K, V, alphas, groups)
    scheme = LeaveOneOut() if groups is None else LeaveGroupsOut(groups)
    for j, a in enumerate(alphas):
        res = loo_residuals(K, V, a) if groups is None else grouped_heldout_residuals(K, V, a, groups)
        torch.testing.assert_close(path[j], V - res, atol=1e-8, rtol=1e-8)
        torch.testing.assert_close(scheme.kernel_residuals(K, V, a), res)
    # the one-λ (Cholesky) branch agrees with the eigen branch
    if groups is not None:
        torch.testing.assert_close(ridge_path_predictions(K, V, [0.3], groups)[0], path[2], atol=1e-9, rtol=1e-9)


def test_fold_function_matches_matrix():
    _, K, V = _kernel()
    groups = torch.tensor([0] * 10 + [1] * 14)
    fold = lambda tr, ho: (K[tr][:, tr], K[ho][:, tr])  # noqa: E731
    torch.testing.assert_close(ridge_path_predictions(fold, V, [0.1, 1.0], groups), ridge_path_predictions(K, V, [0.1, 1.0], groups))
    with pytest.raises(ValueError, match="leave-one-out"):
        loo_path_predictions(fold, V, [0.1])
    with pytest.raises(ValueError, match="alphas"):
        ridge_path_predictions(K, V, [0.0], groups)


def test_heldout_groups():
    videos = torch.tensor([1, 1, 4, 4, 4])
    assert heldout_groups("cross-elevation", videos).tolist() == [1, 1, 4, 4, 4]
    with pytest.raises(ValueError, match="single images"):
        heldout_groups("loo", videos)
    folds = heldout_groups("kfold", videos, cv=2, seed=3)
    assert sorted(folds.tolist()) == [0, 0, 0, 1, 1]
    assert torch.equal(folds, heldout_groups("kfold", videos, cv=2, seed=3))
    with pytest.raises(ValueError, match="two videos"):
        heldout_groups("cross-elevation", torch.tensor([1, 1]))
    with pytest.raises(ValueError, match="heldout"):
        heldout_groups("bootstrap", videos)
    with pytest.raises(ValueError, match="cv"):
        heldout_groups("kfold", videos, cv=9)


def test_heldout_scheme_is_built_once_from_the_setting():
    videos = torch.tensor([1, 1, 4, 4, 4])
    loo = heldout_scheme("loo", videos)
    assert type(loo) is LeaveOneOut and loo.blocks is None
    grouped = heldout_scheme("kfold", videos, cv=2, seed=3)
    assert isinstance(grouped, LeaveGroupsOut)
    assert torch.equal(grouped.blocks, heldout_groups("kfold", videos, cv=2, seed=3))
    assert heldout_scheme("cross-elevation", videos).blocks.tolist() == [1, 1, 4, 4, 4]
    with pytest.raises(ValueError, match="heldout"):
        heldout_scheme("bootstrap", videos)
    assert loo.refit_folds(None, lambda tr, ho: None) is None


def test_path_angular_error_known_answer():
    V = torch.tensor([[1.0, 0.0], [0.0, 1.0]], dtype=torch.float64)  # 0° and 90°
    pred = torch.stack([V, torch.tensor([[0.0, 1.0], [-1.0, 0.0]], dtype=torch.float64)])  # exact; 90° off each
    torch.testing.assert_close(path_angular_error(pred, V), torch.tensor([0.0, 90.0], dtype=torch.float64))


def test_learned_bandwidth_moves_towards_the_heldout_optimum():
    """On an RBF kernel whose held-out error has an interior optimum in the bandwidth, gradient descent
    on log σ (started on the rising side) ends closer to the best grid value than it started and lowers the loss."""
    x, _, _ = _kernel(n=40, seed=1)
    V = torch.stack([torch.cos(2 * x[:, 0]), torch.sin(2 * x[:, 0])], 1)
    groups = torch.arange(40) % 2
    d2 = torch.cdist(x, x).square()

    def build(scales):
        return [torch.exp(-d2 / (2 * scales[0] ** 2))]

    grid = torch.logspace(-1.5, 1.5, 61, dtype=torch.float64)
    err = [grouped_heldout_residuals(build([s])[0], V, 1e-2, groups).pow(2).sum(-1).mean() for s in grid]
    best = float(grid[int(torch.argmin(torch.stack(err)))])
    res = learn_hyperparameters(build, V, LeaveGroupsOut(groups), LearningOptions(
        n_kernels=1, alpha=1e-2, scales=[0.2], learn_alpha=False, steps=150, lr=0.05))
    assert res.history["loss"][-1] < res.history["loss"][0]
    assert abs(torch.log(torch.tensor(res.scales[0] / best))) < abs(torch.log(torch.tensor(0.2 / best)))
    assert res.weights.tolist() == [1.0]


def test_one_alpha_on_a_kernel_that_is_not_positive_definite_takes_the_eigen_path():
    """A bracketing search may try a λ below a near-singular kernel's rounding (K + λI not
    positive definite): the one-λ branch then gives the eigendecomposition's predictions, as the
    grid branch does, instead of raising (a 600-image grid run stopped there)."""
    from rgbdpose.regression.heldout.paths import fold_path_predictions

    g = torch.Generator().manual_seed(3)
    U, _ = torch.linalg.qr(torch.randn(12, 12, generator=g, dtype=torch.float64))
    s = torch.tensor([3.0, 2.0, 1.0, 0.5] + [0.0] * 7 + [-1e-9], dtype=torch.float64)
    K = (U * s) @ U.T  # PSD up to one eigenvalue of -1e-9: rounding of a rank-4 kernel
    V = torch.randn(12, 2, generator=g, dtype=torch.float64)
    tr, ho = torch.arange(12), torch.arange(12)
    folds = [(tr, ho, K, K)]
    assert int(torch.linalg.cholesky_ex(K + 1e-12 * torch.eye(12, dtype=torch.float64))[1]) != 0
    one = fold_path_predictions(folds, V, [1e-12])
    grid = fold_path_predictions(folds, V, [1e-12, 1.0])
    torch.testing.assert_close(one[0], grid[0], atol=1e-6, rtol=1e-6)
    assert torch.isfinite(one).all()


def test_yaw_block_groups_known_answer():
    # two videos of 8 views 45° apart; cv=2: video 1's arc [0, 180) and video 4's [180, 360) form fold 0
    yaw = torch.arange(8, dtype=torch.float64) * 45.0
    videos = torch.tensor([1] * 8 + [4] * 8)
    groups = heldout_groups("yaw-blocks", videos, cv=2, poses=torch.cat([yaw, yaw - 360.0]))  # −360 wraps
    assert groups.tolist() == [0, 0, 0, 0, 1, 1, 1, 1] + [1, 1, 1, 1, 0, 0, 0, 0]
    # every fold holds out 1/cv of each video, and each held-out yaw stays in training at the other video
    g3 = heldout_groups("yaw-blocks", videos, cv=3, poses=torch.cat([yaw, yaw]))
    for g in range(3):
        out = g3 == g
        assert set(yaw[out[:8]].tolist()).isdisjoint(yaw[out[8:]].tolist())
    # 8 arcs of 45° in 2 folds: alternate views of each video, staggered
    g8 = heldout_groups("yaw-blocks", videos, cv=2, poses=torch.cat([yaw, yaw]), arcs=8)
    assert g8.tolist() == [0, 1] * 4 + [1, 0] * 4
    with pytest.raises(ValueError, match="yaw_arcs"):
        heldout_groups("yaw-blocks", videos, cv=3, poses=torch.cat([yaw, yaw]), arcs=2)
    with pytest.raises(ValueError, match="poses"):
        heldout_groups("yaw-blocks", videos, cv=2)
    with pytest.raises(ValueError, match="two videos"):
        heldout_groups("yaw-blocks", torch.tensor([1, 1]), cv=2, poses=torch.tensor([0.0, 180.0]))
    with pytest.raises(ValueError, match="no training image"):
        heldout_groups("yaw-blocks", torch.tensor([1, 1, 4, 4]), cv=3, poses=torch.zeros(4))  # arc 0 only
