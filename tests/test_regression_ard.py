"""ARD kernels learned on the held-out loss: references, gradients, relevance and the guard."""

import math

import numpy as np
import pytest
import torch

from rgbdpose.kernels import median_heuristic, rbf_kernel, set_kernel
from rgbdpose.regression.weighting.ard import (ARDSettings, ARDStart, Coordinates, FoldCoordinates,
                                     ard_fold_pairs, ard_kernels, ard_objective, learn_ard)
from rgbdpose.regression.circular import angles_to_targets, targets_to_angles
from rgbdpose.regression.weighting.early_stopping import GuardSettings, monitor_mask, sector_monitor_mask
from rgbdpose.regression.weighting.learned import heldout_loss


def problem(n=48, k=5, dv=6, dz=5, informative=2, noise=1.0, seed=0):
    """Images whose first ``informative`` visual and depth dimensions carry (cos, sin) of the
    pose; the others are per-image noise of scale ``noise`` (shared by the image's features)."""
    g = torch.Generator().manual_seed(seed)
    theta = torch.rand(n, generator=g, dtype=torch.float64) * 360
    c = angles_to_targets(theta)
    y = noise * torch.randn(n, 1, dv, generator=g, dtype=torch.float64).expand(n, k, dv).clone()
    y = y + 0.05 * torch.randn(n, k, dv, generator=g, dtype=torch.float64)
    y[..., :informative] = c[:, None, :informative] + 0.05 * torch.randn(n, k, informative, generator=g, dtype=torch.float64)
    valid = torch.rand(n, k, generator=g) > 0.2
    valid[:, 0] = True
    z = noise * torch.randn(n, dz, generator=g, dtype=torch.float64)
    z[:, :informative] = c[:, :informative] + 0.05 * torch.randn(n, informative, generator=g, dtype=torch.float64)
    return theta, y, valid, z


def coordinates(y, v, z, idx=None, training=True):
    idx = torch.arange(len(y)) if idx is None else idx
    if not training:
        return Coordinates(y[idx], v[idx], z[idx])
    return Coordinates(y[idx], v[idx], z[idx], float(median_heuristic(y[idx], v[idx])), float(median_heuristic(z[idx])))


def two_folds(y, v, z):
    """Even images against odd ones and back: the cross-elevation scheme's shape."""
    ev, od = torch.arange(0, len(y), 2), torch.arange(1, len(y), 2)
    return [FoldCoordinates(ev, od, coordinates(y, v, z, ev), coordinates(y, v, z, od, False)),
            FoldCoordinates(od, ev, coordinates(y, v, z, od), coordinates(y, v, z, ev, False))]


def _loop_kernels(train, rows, s, t):
    """K and G by loops over image pairs, feature pairs and dimensions (numpy)."""
    ya, va, za = rows.y.numpy(), rows.valid.numpy(), rows.z.numpy()
    yb, vb, zb = train.y.numpy(), train.valid.numpy(), train.z.numpy()
    K, G = np.zeros((len(ya), len(yb))), np.zeros((len(ya), len(yb)))
    for a in range(len(ya)):
        for b in range(len(yb)):
            terms = [math.exp(-0.5 * sum(((ya[a, i, c] - yb[b, j, c]) / s[c]) ** 2 for c in range(len(s))))
                     for i in range(ya.shape[1]) if va[a, i] for j in range(yb.shape[1]) if vb[b, j]]
            K[a, b] = sum(terms) / len(terms)
            G[a, b] = math.exp(-0.5 * sum(((za[a, c] - zb[b, c]) / t[c]) ** 2 for c in range(len(t))))
    return K, G


def test_kernels_match_a_loop_reference():
    theta, y, v, z = problem(n=6, k=3, dv=3, dz=2)
    tr, ho = coordinates(y, v, z, torch.arange(4)), coordinates(y, v, z, torch.arange(4, 6), False)
    u, w = torch.tensor([-0.3, 0.2, 0.9], dtype=torch.float64), torch.tensor([0.4, -0.1], dtype=torch.float64)
    s, t = (tr.sigma_rgb * u.exp()).numpy(), (tr.sigma_depth * w.exp()).numpy()
    for rows in (None, ho):
        K, G = ard_kernels(tr, u, w, rows)
        K_ref, G_ref = _loop_kernels(tr, tr if rows is None else rows, s, t)
        np.testing.assert_allclose(K.numpy(), K_ref, rtol=1e-10)
        np.testing.assert_allclose(G.numpy(), G_ref, rtol=1e-10)


def test_start_is_the_scalar_kernels():
    """All log-scales = log(scale): the kernels of mkl-learned at that scale."""
    theta, y, v, z = problem(n=8)
    tr = coordinates(y, v, z)
    u, w = torch.full((6,), math.log(1.5), dtype=torch.float64), torch.full((5,), math.log(0.7), dtype=torch.float64)
    K, G = ard_kernels(tr, u, w)
    torch.testing.assert_close(K, set_kernel(y, v, y, v, tr.sigma_rgb * 1.5))
    torch.testing.assert_close(G, rbf_kernel(z, z, tr.sigma_depth * 0.7))
    Kc, _ = ard_kernels(tr, u, w, normalize="cosine")
    torch.testing.assert_close(Kc.diagonal(), torch.ones(8, dtype=torch.float64))


def test_objective_matches_a_brute_force_ridge():
    theta, y, v, z = problem(n=8, k=3, dv=3, dz=2)
    folds, V = two_folds(y, v, z), angles_to_targets(theta)
    u, w = torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64), torch.tensor([0.2, 0.0], dtype=torch.float64)
    eta, alpha = torch.tensor([0.3, 0.7], dtype=torch.float64), 0.05
    pred = np.zeros((8, 2))
    for f in folds:
        s, t = (f.train.sigma_rgb * u.exp()).numpy(), (f.train.sigma_depth * w.exp()).numpy()
        Ktr, Gtr = _loop_kernels(f.train, f.train, s, t)
        Kho, Gho = _loop_kernels(f.train, f.heldout, s, t)
        A = 0.3 * Ktr + 0.7 * Gtr + alpha * np.eye(len(Ktr))
        pred[f.heldout_index.numpy()] = (0.3 * Kho + 0.7 * Gho) @ np.linalg.solve(A, V[f.train_index].numpy())
    cos = (pred * V.numpy()).sum(1) / np.linalg.norm(pred, axis=1)
    mon = sector_monitor_mask(theta, 4)
    obj, m = ard_objective(folds, V, eta, alpha, u, w, monitor=mon)
    assert float(obj) == pytest.approx(float(np.mean(1 - cos[~mon.numpy()])), rel=1e-10)
    assert float(m) == pytest.approx(float(np.mean(1 - cos[mon.numpy()])), rel=1e-10)
    full, none = ard_objective(folds, V, eta, alpha, u, w)
    assert none is None and float(full) == pytest.approx(float(np.mean(1 - cos)), rel=1e-10)


@pytest.mark.parametrize("normalize", ["none", "cosine"])
def test_objective_gradcheck(normalize):
    theta, y, v, z = problem(n=8, k=3, dv=3, dz=2)
    folds, V = two_folds(y, v, z), angles_to_targets(theta)

    def f(logits, log_alpha, u, w):
        return ard_objective(folds, V, torch.softmax(logits, 0), log_alpha.exp(), u, w, normalize=normalize)[0]

    args = (torch.tensor([0.2, -0.1], dtype=torch.float64, requires_grad=True),
            torch.tensor(math.log(0.05), dtype=torch.float64, requires_grad=True),
            torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64, requires_grad=True),
            torch.tensor([0.2, 0.0], dtype=torch.float64, requires_grad=True))
    assert torch.autograd.gradcheck(f, args)


def test_relevance_shrinks_on_dimensions_without_the_pose():
    theta, y, v, z = problem(n=48, informative=2)
    res = learn_ard(two_folds(y, v, z), angles_to_targets(theta),
                    settings=ARDSettings(guard=GuardSettings(steps=60, patience=None, monitor_sectors=0)))
    h = res.history
    assert h["objective"][-1] < 0.5 * h["objective"][0]
    # start: every log-scale 0; the noise dimensions' bandwidths grow, the pose's shrink
    assert bool((res.rgb_log_scales[2:] > 0.3).all()) and bool((res.rgb_log_scales[:2] < 0).all())
    assert bool((res.depth_log_scales[2:] > 0.3).all())
    assert float(res.rgb_relevance[:2].min()) > 3 * float(res.rgb_relevance[2:].max())
    assert float(res.depth_relevance[:2].min()) > float(res.depth_relevance[2:].max())


def test_step_zero_is_the_start():
    theta, y, v, z = problem(n=16)
    folds, V = two_folds(y, v, z), angles_to_targets(theta)
    start = ARDStart(weights=(0.6, 0.4), alpha=0.02, rgb_scale=1.3, depth_scale=0.8)
    res = learn_ard(folds, V, start=start, settings=ARDSettings(guard=GuardSettings(steps=0, monitor_sectors=0)))
    obj, _ = ard_objective(folds, V, torch.tensor([0.6, 0.4], dtype=torch.float64), 0.02,
                           torch.full((6,), math.log(1.3), dtype=torch.float64),
                           torch.full((5,), math.log(0.8), dtype=torch.float64))
    assert res.history["objective"][0] == pytest.approx(float(obj), rel=1e-10)
    torch.testing.assert_close(res.weights, torch.tensor([0.6, 0.4], dtype=torch.float64))


def test_early_stopping_stops_before_the_objectives_minimum():
    """No dimension carries the pose: whatever the objective gains is fitted noise."""
    theta, y, v, z = problem(n=24, k=3, dv=12, dz=12, informative=0, seed=0)
    folds, V, mon = two_folds(y, v, z), angles_to_targets(theta), sector_monitor_mask(theta, 4)
    free = learn_ard(folds, V, monitor=mon, settings=ARDSettings(guard=GuardSettings(steps=120, lr=0.1, patience=None)))
    stopped = learn_ard(folds, V, monitor=mon, settings=ARDSettings(guard=GuardSettings(steps=120, lr=0.1, patience=15)))
    obj, monitor = np.array(free.history["objective"]), np.array(free.history["monitor"])
    assert obj[-1] < 0.3 * obj[0]  # the objective keeps falling ...
    b = stopped.history["best_step"]
    assert b < stopped.history["stopped_step"] < 120 and b < int(obj.argmin())
    assert monitor[-1] > monitor[b]  # ... while what it did not see got worse after the stop
    assert len(stopped.history["monitor"]) == stopped.history["stopped_step"] + 1


def test_weight_decay_holds_the_scales_near_the_start():
    theta, y, v, z = problem(n=24, k=3, dv=12, dz=12, informative=0, seed=0)
    folds, V = two_folds(y, v, z), angles_to_targets(theta)
    spread = []
    for decay in (0.0, 10.0):
        g = GuardSettings(steps=40, lr=0.1, patience=None, monitor_sectors=0, weight_decay=decay)
        res = learn_ard(folds, V, settings=ARDSettings(guard=g))
        spread.append(float(res.rgb_log_scales.abs().mean() + res.depth_log_scales.abs().mean()))
        assert (res.history["penalty"][-1] > 0) == (decay > 0)
    assert spread[1] < 0.5 * spread[0]


def test_learned_kernels_predict_new_poses():
    """learn_ard on the folds (monitor: every other pose sector), then one ridge on all training
    images' ARD kernels, as mkl-ard's search and PoseRegressor do (scikit-learn's ridge here)."""
    from sklearn.kernel_ridge import KernelRidge as SkKernelRidge

    theta, y, v, z = problem(n=40, informative=2)
    s = ARDSettings(guard=GuardSettings(steps=20, monitor_sectors=4))
    V = angles_to_targets(theta[:32])
    res = learn_ard(two_folds(y[:32], v[:32], z[:32]), V, settings=s, monitor=monitor_mask(theta[:32], s.guard))
    assert res.history["monitor"][0] is not None
    train, test = coordinates(y, v, z, torch.arange(32)), coordinates(y, v, z, torch.arange(32, 40), False)
    with torch.no_grad():
        (K, G), (Kt, Gt) = (ard_kernels(train, res.rgb_log_scales, res.depth_log_scales, rows, s.normalize)
                            for rows in (None, test))
    w = res.weights.double()
    kr = SkKernelRidge(alpha=res.alpha, kernel="precomputed").fit((w[0] * K + w[1] * G).numpy(), V.numpy())
    pred = targets_to_angles(torch.from_numpy(kr.predict((w[0] * Kt + w[1] * Gt).numpy())))
    err = torch.remainder(pred - theta[32:] + 180, 360) - 180
    assert pred.shape == (8,) and float(err.abs().mean()) < 20


def test_bad_monitor():
    theta, y, v, z = problem(n=8)
    with pytest.raises(ValueError, match="both sides"):
        learn_ard(two_folds(y, v, z), angles_to_targets(theta), monitor=torch.zeros(8, dtype=torch.bool))
    with pytest.raises(ValueError, match="bool tensor of shape"):
        learn_ard(two_folds(y, v, z), angles_to_targets(theta), monitor=torch.zeros(7, dtype=torch.bool))


def test_coordinates_of_the_kernel_stage_give_its_kernels_at_the_start(synthetic, emb_kwargs, cosine):
    """Read out of ImageKernels / FoldKernels, the ARD kernels at equal log-scales are the stage's own."""
    from rgbdpose.embedding.category import CategoryEmbedding
    from rgbdpose.embedding.settings import EmbeddingSettings
    from rgbdpose.features.descriptors import FeatureSet
    from rgbdpose.kernels.stage import ImageKernels
    from rgbdpose.regression.heldout.fold_kernels import FoldKernels
    from rgbdpose.regression.weighting.ard import coordinates_of, fold_coordinates_of, query_coordinates_of
    from rgbdpose.regression.heldout.paths import heldout_folds

    p = np.arange(0, 360, 30.0)
    train = FeatureSet.cat([synthetic(p, [1] * len(p), 0), synthetic(p + 3, [4] * len(p), 1)])
    test = synthetic(p + 5, [2] * len(p), 2)
    kernels = ImageKernels(CategoryEmbedding(EmbeddingSettings(**emb_kwargs)).fit(train), train, cosine)
    r, d = 1.5, 0.7
    u = lambda c: torch.full((c.y.shape[-1],), math.log(r), dtype=torch.float64)  # noqa: E731
    w = lambda c: torch.full((c.z.shape[-1],), math.log(d), dtype=torch.float64)  # noqa: E731

    tol = dict(rtol=1e-5, atol=1e-6)  # float32 coordinates: y / s at 1 against y at s differ by rounding
    full = coordinates_of(kernels)
    for got, want in zip(ard_kernels(full, u(full), w(full), normalize="cosine"), kernels.train(r, d)):
        torch.testing.assert_close(got, want.double(), **tol)
    got_t = ard_kernels(full, u(full), w(full), query_coordinates_of(kernels, test), normalize="cosine")
    for got, want in zip(got_t, kernels.test(test, r, d)):
        torch.testing.assert_close(got, want.double(), **tol)

    refit = []
    for tr, ho in heldout_folds(train.videos):
        part = train.subset(tr)
        kern = ImageKernels(CategoryEmbedding(EmbeddingSettings(**emb_kwargs)).fit(part), part, cosine)
        refit.append((tr, ho, kern, train.subset(ho)))
    for fk in (FoldKernels(refit, kernels, "refit"), FoldKernels.shared(kernels, train.videos)):
        coords = fold_coordinates_of(fk)
        c0 = coords[0].train
        mine = ard_fold_pairs(coords, u(c0), w(c0), normalize="cosine")
        for (tr, ho, ktr, kho), (tr2, ho2, ktr2, kho2) in zip(mine, fk.pairs(r, d)):
            assert torch.equal(tr, tr2) and torch.equal(ho, ho2)
            for a, b in zip(ktr + kho, ktr2 + kho2):
                torch.testing.assert_close(a, b.double(), **tol)
