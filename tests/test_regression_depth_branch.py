"""The end-to-end depth branch: the closed-form start, a sklearn reference, gradcheck, a repeated
kept eigenvalue, dHOG's depth normalisation, and the learner with the ridge fitted on its kernels."""

import math

import numpy as np
import pytest
import torch

from rgbdpose.regression.heldout.schemes import LeaveOneOut
from sklearn.kernel_ridge import KernelRidge as SkKernelRidge

from rgbdpose.embedding import GlobalEmbedding
from rgbdpose.features.hog import dhog
from rgbdpose.kernels import median_heuristic, rbf_kernel
from rgbdpose.regression.circular import angles_to_targets, targets_to_angles
from rgbdpose.regression.weighting.depth_branch import (DepthBranchSettings, DepthBranchStart, DepthFold,
                                              depth_branch_kernels, depth_branch_objective, learn_depth_branch)
from rgbdpose.regression.weighting.early_stopping import GuardSettings, monitor_mask


def descriptors(n=24, D=6, seed=0, noise=0.3):
    """Descriptors on a noisy closed curve of the pose, in D dimensions."""
    g = torch.Generator().manual_seed(seed)
    theta = torch.rand(n, generator=g, dtype=torch.float64) * 360
    r = torch.deg2rad(theta)
    base = torch.stack([torch.cos(r), torch.sin(r), torch.cos(2 * r), torch.sin(2 * r)], -1)
    x = torch.cat([base, torch.zeros(n, max(0, D - 4), dtype=torch.float64)], 1)[:, :D]
    return theta, x + noise * torch.randn(n, D, generator=g, dtype=torch.float64)


def two_folds(x, theta=None):
    ev, od = torch.arange(0, len(x), 2), torch.arange(1, len(x), 2)
    p = (lambda i: None) if theta is None else (lambda i: theta[i])
    return [DepthFold(ev, od, x[ev], x[od], p(ev)), DepthFold(od, ev, x[od], x[ev], p(od))]


def test_start_is_the_closed_form_branch():
    """Scales 1: GlobalEmbedding's coordinates and the kernel stage's G at its median heuristic."""
    theta, x = descriptors(30)
    xtr, xte = x[:20], x[20:]
    G_tr, G_te = depth_branch_kernels(xtr, xte, 1.0, 1.5, 5)
    ge = GlobalEmbedding(n_components=5, pose_prior=False).fit(xtr)
    z, zt = ge.embedding_, ge.transform(xte)
    sig = float(median_heuristic(z)) * 1.5
    torch.testing.assert_close(G_tr, rbf_kernel(z, z, sig))
    torch.testing.assert_close(G_te, rbf_kernel(zt, z, sig))


def test_objective_matches_sklearn_on_the_closed_form_pipeline():
    theta, x = descriptors(24)
    V = angles_to_targets(theta)
    folds = two_folds(x)
    pred = np.zeros((24, 2))
    for f in folds:
        ge = GlobalEmbedding(n_components=4, pose_prior=False).fit(f.x_train)
        z, zh = ge.embedding_, ge.transform(f.x_heldout)
        sig = float(median_heuristic(z)) * 0.8
        kr = SkKernelRidge(alpha=0.05, kernel="precomputed").fit(rbf_kernel(z, z, sig).numpy(), V[f.train_index].numpy())
        pred[f.heldout_index.numpy()] = kr.predict(rbf_kernel(zh, z, sig).numpy())
    cos = (pred * V.numpy()).sum(1) / np.linalg.norm(pred, axis=1)
    obj, mon = depth_branch_objective(folds, V, 1.0, 0.8, 0.05, settings=DepthBranchSettings(n_components=4))
    assert mon is None and float(obj) == pytest.approx(float(np.mean(1 - cos)), rel=1e-8)


def test_gradcheck_in_the_scales_lambda_and_the_descriptors():
    theta, x = descriptors(12, D=4)
    V = angles_to_targets(theta)
    s = DepthBranchSettings(n_components=3)
    ev, od = torch.arange(0, 12, 2), torch.arange(1, 12, 2)

    def f(a, b, log_alpha, xtr):
        folds = [DepthFold(ev, od, xtr, x[od]), DepthFold(od, ev, x[od], xtr)]
        return depth_branch_objective(folds, V, a.exp(), b.exp(), log_alpha.exp(), settings=s)[0]

    args = (torch.tensor(0.1, dtype=torch.float64, requires_grad=True),
            torch.tensor(-0.2, dtype=torch.float64, requires_grad=True),
            torch.tensor(math.log(0.05), dtype=torch.float64, requires_grad=True),
            x[ev].clone().requires_grad_(True))
    assert torch.autograd.gradcheck(f, args)


def _circle_problem(n=16):
    """Training descriptors evenly on a circle (a circulant graph): the first non-trivial
    eigenvalue of its Laplacian is double, and d = 2 keeps both copies."""
    ang_a = torch.arange(n, dtype=torch.float64) * 360 / n
    ang_b = ang_a + 180 / n

    def pts(a):
        r = torch.deg2rad(a)
        return torch.stack([torch.cos(r), torch.sin(r)], -1)

    g = torch.Generator().manual_seed(0)
    poses = 3 * torch.cat([ang_a, ang_b]) + 40 * torch.randn(2 * n, generator=g, dtype=torch.float64)
    ia, ib = torch.arange(n), torch.arange(n, 2 * n)
    return [DepthFold(ia, ib, pts(ang_a), pts(ang_b)), DepthFold(ib, ia, pts(ang_b), pts(ang_a))], angles_to_targets(poses)


def test_repeated_kept_eigenvalue_is_finite_and_matches_finite_differences():
    from rgbdpose.embedding.dense_eigenmap import dense_eigenmap, image_affinity, median_distance

    folds, V = _circle_problem()
    x = folds[0].x_train
    lam = dense_eigenmap(image_affinity(x, median_distance(x) * 0.5), 2)[1]
    assert float(lam[1] - lam[0]) < 1e-12  # the kept pair coincides

    def loss(scale, backward):
        s = DepthBranchSettings(n_components=2, eig_backward=backward)
        return depth_branch_objective(folds, V, scale, 1.0, 0.1, settings=s)[0]

    grads = {}
    for backward in ("subspace", "eigh"):
        g = torch.tensor(0.5, dtype=torch.float64, requires_grad=True)
        loss(g, backward).backward()
        grads[backward] = g.grad
    h = 1e-5
    with torch.no_grad():
        fd = (loss(torch.tensor(0.5 + h, dtype=torch.float64), "subspace")
              - loss(torch.tensor(0.5 - h, dtype=torch.float64), "subspace")) / (2 * h)
    assert abs(float(fd)) > 1e-3  # a real gradient, not a trivial zero
    assert bool(torch.isfinite(grads["subspace"])) and float(grads["subspace"]) == pytest.approx(float(fd), rel=1e-6)
    assert not bool(torch.isfinite(grads["eigh"]))  # eigh's own backward: 0/0 between the kept pair


def test_dhog_is_flat_in_its_depth_normalisation():
    """Why dhog's depth_scale is not made a tensor: per-cell L2-Hys cancels it (up to eps)."""
    g = torch.Generator().manual_seed(0)
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, 72), torch.linspace(-1, 1, 72), indexing="ij")
    depth = (1.0 + 0.2 * torch.exp(-(xx**2 + yy**2) * 3) + 0.01 * torch.rand(72, 72, generator=g))[None, None]
    a, b = dhog(depth.double(), depth_scale=1000.0), dhog(depth.double(), depth_scale=1100.0)
    assert float((a - b).norm() / a.norm()) < 1e-6


def test_learner_lowers_the_objective_and_keeps_the_guard():
    theta, x = descriptors(40, noise=0.2)
    V = angles_to_targets(theta)
    s = DepthBranchSettings(n_components=4, guard=GuardSettings(steps=25, lr=0.1, patience=None, monitor_sectors=0))
    res = learn_depth_branch(two_folds(x), V, start=DepthBranchStart(graph_scale=4.0, kernel_scale=4.0), settings=s)
    h = res.history
    assert h["objective"][-1] < 0.8 * h["objective"][0]
    assert len(h["graph_scale"]) == 26 and h["monitor"] == [None] * 26
    decayed = learn_depth_branch(two_folds(x), V, start=DepthBranchStart(graph_scale=4.0, kernel_scale=4.0),
                                 settings=DepthBranchSettings(n_components=4, guard=GuardSettings(
                                     steps=25, lr=0.1, patience=None, monitor_sectors=0, weight_decay=100.0)))
    assert abs(math.log(decayed.graph_scale / 4.0)) < abs(math.log(res.graph_scale / 4.0))


def _learn_and_predict(x, theta, tr, te, s, K=None):
    """learn_depth_branch on two folds of ``tr`` (monitor: every other pose sector), then a ridge
    (scikit-learn's) on all of ``tr``'s kernels, as mkl-depth-e2e's search and PoseRegressor do;
    ``K``: a fixed visual kernel on every image, fused with G."""
    folds = two_folds(x[tr], theta[tr])
    Ktr = None if K is None else K[tr][:, tr]
    visual = None if K is None else [(Ktr[f.train_index][:, f.train_index], Ktr[f.heldout_index][:, f.train_index])
                                     for f in folds]
    V = angles_to_targets(theta[tr])
    res = learn_depth_branch(folds, V, settings=s, visual=visual, monitor=monitor_mask(theta[tr], s.guard))
    with torch.no_grad():
        G, Gt = depth_branch_kernels(x[tr], x[te], res.graph_scale, res.kernel_scale, s.n_components,
                                     poses=theta[tr] if s.pose_prior else None, sigma_theta=s.sigma_theta,
                                     oos_neighbors=s.oos_neighbors)
    if K is not None:
        G, Gt = (res.weights[0] * k + res.weights[1] * g for k, g in ((Ktr, G), (K[te][:, tr], Gt)))
    kr = SkKernelRidge(alpha=res.alpha, kernel="precomputed").fit(G.numpy(), V.numpy())
    return res, targets_to_angles(torch.from_numpy(kr.predict(Gt.numpy())))


def test_learned_branch_predicts_with_and_without_a_visual_kernel():
    theta, x = descriptors(48, noise=0.2)
    tr, te = torch.arange(40), torch.arange(40, 48)
    # the dense weighted mean pulls test points to the centre of a circle: 5 neighbours keep them on it
    s = DepthBranchSettings(n_components=4, oos_neighbors=5, guard=GuardSettings(steps=10, monitor_sectors=4))
    res, pred = _learn_and_predict(x, theta, tr, te, s)
    err = torch.remainder(pred - theta[te] + 180, 360) - 180
    assert float(err.abs().mean()) < 30 and res.weights is None
    assert res.history["monitor"][0] is not None
    s = DepthBranchSettings(n_components=4, pose_prior=True, guard=GuardSettings(steps=10, monitor_sectors=4))
    # a fused visual kernel (here an RBF on the pose-free noise: little use, but it must be carried)
    res, pred = _learn_and_predict(x, theta, tr, te, s, K=rbf_kernel(x, x, 3.0))
    assert res.weights.shape == (2,) and pred.shape == (8,)


def test_a_dimension_above_a_small_training_part_is_capped_and_a_bad_start_says_why():
    """A held-out fold of a small instance (50 images) under the category's 75-d dHOG embedding:
    the eigenmap keeps p - 1 dimensions, as embedding.dhog_dim=auto does for the fold embeddings
    (before, dense_eigenmap's ValueError surfaced as "the initial held-out loss is not finite")."""
    from rgbdpose.regression.weighting.depth_branch import depth_branch_kernels
    from rgbdpose.regression.weighting.learned import LearningOptions, learn_hyperparameters

    _, x = descriptors(n=12)
    capped = depth_branch_kernels(x, x[:3], 1.0, 1.0, 75)
    exact = depth_branch_kernels(x, x[:3], 1.0, 1.0, 11)
    for a, b in zip(capped, exact):
        torch.testing.assert_close(a, b)

    def bad_kernels(_scales):
        raise ValueError("expected 1 <= n_components < n = 12, got 75")

    with pytest.raises(FloatingPointError, match="not finite: ValueError: expected 1 <= n_components"):
        learn_hyperparameters(bad_kernels, angles_to_targets(torch.zeros(12, dtype=torch.float64)), LeaveOneOut(),
                              LearningOptions(n_kernels=1, steps=1))
