"""Learned MKL's objectives and bounds (issue 31): the Gaussian-process evidence against
scikit-learn, the bounded reparametrisation's range and gradient, a known-answer recovery of a
generating bandwidth, and the regressor keeping every learned value in LEARNED_RANGES."""

import math

import numpy as np
import pytest
import torch

from rgbdpose.regression.heldout.fold_kernels import FoldKernels
from rgbdpose.regression.heldout.schemes import FoldPairs, LeaveGroupsOut, LeaveOneOut, LeaveOneOutKernels

from rgbdpose.regression.weighting.learned import (LEARNED_RANGES, BoundedLog, LearningOptions, heldout_loss, learn_hyperparameters,
                                         marginal_likelihood_loss)
from rgbdpose.regression.pose import PoseRegressor
from rgbdpose.regression.settings import LearnedSettings, RegressionSettings

D = torch.float64


pytestmark = pytest.mark.usefixtures("one_thread")  # tiny matrices: one thread (conftest.py)


def _rbf(X, s):
    return torch.exp(-torch.cdist(X, X) ** 2 / (2 * s * s))


def test_marginal_likelihood_matches_sklearn_gaussian_process():
    """−log p(Y)/(n t) at the profiled output scale equals scikit-learn's GP log marginal
    likelihood with that scale and noise c·λ; it does not depend on the kernel's magnitude."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 3))
    th = rng.uniform(0, 2 * np.pi, 40)
    Y = np.stack([np.cos(th), np.sin(th)], 1)
    ls, lam = 1.3, 0.05
    K = torch.tensor(RBF(ls)(X))
    Yc = Y - Y.mean(0)
    c = np.trace(Yc.T @ np.linalg.solve(K.numpy() + lam * np.eye(40), Yc)) / 80
    gp = GaussianProcessRegressor(ConstantKernel(c, "fixed") * RBF(ls, "fixed") + WhiteKernel(c * lam, "fixed"),
                                  alpha=0.0, optimizer=None).fit(X, Yc)
    mine = float(marginal_likelihood_loss(K, torch.tensor(Y), lam))
    assert mine == pytest.approx(-gp.log_marginal_likelihood_value_ / 80, rel=1e-10)
    # amplitude-free: 3K with 3λ is the same model
    assert float(marginal_likelihood_loss(3 * K, torch.tensor(Y), 3 * lam)) == pytest.approx(mine, rel=1e-10)
    with pytest.raises(torch.linalg.LinAlgError, match="not positive definite"):
        marginal_likelihood_loss(-torch.eye(4, dtype=D), torch.ones(4, 2, dtype=D), 0.1)


def test_bounded_log_stays_in_range_and_round_trips():
    m = BoundedLog(1e-4, 10.0)
    u = torch.linspace(-60, 60, 241, dtype=D)
    x = m.value(u)
    assert float(x.min()) >= 1e-4 * (1 - 1e-12) and float(x.max()) <= 10.0 * (1 + 1e-12)
    assert bool((x[1:] >= x[:-1]).all())  # monotone
    for v in (1e-3, 0.01, 1.0, 7.0):
        assert float(m.value(torch.tensor(m.free(v), dtype=D))) == pytest.approx(v, rel=1e-9)
    # a start outside is clamped just inside, and reported on an edge
    assert float(m.value(torch.tensor(m.free(1e-9), dtype=D))) == pytest.approx(1e-4, rel=1e-4)
    assert m.on_edge(1.0001e-4) and m.on_edge(9.99) and not m.on_edge(0.03)
    with pytest.raises(ValueError, match="lo < hi"):
        BoundedLog(1.0, 0.5)


@pytest.mark.parametrize("objective", ["marginal-likelihood", "loo-cosine"])
def test_bounded_objectives_have_the_gradient_gradcheck_measures(objective):
    """The learned parameters (η's logits, λ's and a bandwidth's free values) get exact gradients
    through the bounded maps, the kernel, and the Cholesky or leave-one-out solve."""
    g = torch.Generator().manual_seed(0)
    X = torch.randn(14, 2, generator=g, dtype=D)
    th = torch.rand(14, generator=g, dtype=D) * 2 * math.pi
    V = torch.stack([th.cos(), th.sin()], 1)
    K1 = _rbf(torch.randn(14, 3, generator=g, dtype=D), 1.5)
    a_map, s_map = BoundedLog(1e-3, 10.0), BoundedLog(*LEARNED_RANGES["scale"])

    def f(logits, ua, us):
        w = torch.softmax(logits, 0)
        K = w[0] * K1 + w[1] * _rbf(X, s_map.value(us))
        lam = a_map.value(ua)
        if objective == "marginal-likelihood":
            return marginal_likelihood_loss(K, V, lam)
        return heldout_loss(LeaveOneOut().kernel_residuals(K, V, lam), V, "cosine")

    args = (torch.tensor([0.3, -0.2], dtype=D, requires_grad=True), torch.tensor(-0.5, dtype=D, requires_grad=True),
            torch.tensor(0.4, dtype=D, requires_grad=True))
    assert torch.autograd.gradcheck(f, args, eps=1e-6, atol=1e-7)


def test_evidence_recovers_the_generating_bandwidth_and_noise():
    """Targets drawn from a GP with a known bandwidth and noise: maximising the evidence over the
    bounded bandwidth scale and λ finds both (a known answer, not a fit of our own outputs)."""
    g = torch.Generator().manual_seed(3)
    n, s_true, lam_true = 240, 0.6, 0.05
    X = torch.rand(n, 2, generator=g, dtype=D) * 4
    K = _rbf(X, s_true) + lam_true * torch.eye(n, dtype=D)
    Y = torch.linalg.cholesky(K) @ torch.randn(n, 4, generator=g, dtype=D)

    def build(scales):
        return [_rbf(X, scales[0])]

    res = learn_hyperparameters(build, Y, LeaveOneOut(), LearningOptions(
        n_kernels=1, alpha=0.5, scales=[1.5], steps=100, optimizer="lbfgs", objective="marginal-likelihood",
        bounds={"alpha_rel": (1e-4, 10.0), "scale": (0.1, 10.0)}))
    assert res.scales[0] == pytest.approx(s_true, rel=0.15)
    assert res.alpha == pytest.approx(lam_true, rel=0.5)
    assert res.history["on_edge"] == {"alpha": False, "scales": [False]}
    # the objective's name is "criterion": "objective" is a guarded descent's curve, and a history
    # holding it is drawn as one (rgbdpose.report.learning_curves)
    assert res.history["criterion"] == "marginal-likelihood" and "objective" not in res.history
    with pytest.raises(ValueError, match="folds"):
        learn_hyperparameters(build, Y, FoldKernels([], None, "shared"),
                              LearningOptions(n_kernels=1, scales=[1.0], objective="marginal-likelihood"))


def test_bounds_hold_where_the_unbounded_lambda_runs_away():
    """Noise-free targets on near-duplicate samples: leave-one-out rewards interpolation, so
    the unbounded λ runs towards 0; bounded, it stops at the lower end of its range, which is
    reported as an edge."""
    th = torch.linspace(0, 2 * math.pi, 25, dtype=D)[:-1]
    V = torch.stack([th.cos(), th.sin()], 1)
    K = _rbf(V, 0.7)  # the targets are a smooth function of the inputs: interpolation is exact

    def build(_scales):
        return [K]

    kw = dict(n_kernels=1, alpha=0.01, learn_scales=False, steps=60, optimizer="lbfgs", loss="mse")
    free = learn_hyperparameters(build, V, LeaveOneOut(), LearningOptions(**kw))
    bounded = learn_hyperparameters(build, V, LeaveOneOut(), LearningOptions(bounds=LEARNED_RANGES, **kw))
    diag = float(K.diagonal().mean())
    assert free.alpha < 1e-4 * diag  # below the range: interpolation
    lo, hi = (x * diag for x in LEARNED_RANGES["alpha_rel"])
    assert lo * (1 - 1e-9) <= bounded.alpha <= hi
    assert bounded.alpha == pytest.approx(lo, rel=0.15) and bounded.history["on_edge"]["alpha"]
    assert all(lo * (1 - 1e-9) <= a <= hi for a in bounded.history["alpha"])


@pytest.fixture(scope="module")
def kernels(synthetic_split, cosine):
    from rgbdpose.kernels.stage import ImageKernels

    train, _, emb = synthetic_split
    return ImageKernels(emb, train, cosine)


@pytest.mark.parametrize("objective", ["heldout", "loo", "marginal-likelihood"])
def test_every_objective_recovers_pose_with_values_in_range(synthetic_split, kernels, objective):
    from rgbdpose.evaluation.metrics import pose_accuracy

    train, test, _ = synthetic_split
    settings = RegressionSettings(learned=LearnedSettings(steps=30, objective=objective, learn_alpha=True,
                                                          learn_bandwidths=True))
    reg = PoseRegressor("mkl-learned", settings).fit(train, kernels)
    acc = pose_accuracy(reg.predict(test, kernels), test.poses.numpy())
    assert np.median(acc) > 90, (objective, np.median(acc))
    h = reg.hyperparameters()
    for key in ("rgb_scale", "depth_scale"):
        lo, hi = LEARNED_RANGES["scale"]
        assert lo * (1 - 1e-9) <= h[key] <= hi * (1 + 1e-9), (key, h[key])
    diag = float(kernels.train()[0].diagonal().mean())  # cosine kernels: unit diagonals
    assert 1e-4 * diag * (1 - 1e-6) <= h["alpha"] <= 10 * diag * (1 + 1e-6)
    assert reg.history_ is not None and all(math.isfinite(a) for a in reg.history_["alpha"])
    assert set(h["on_edge"]) == {"alpha", "rgb_scale", "depth_scale"}


def test_objective_setting_is_checked():
    with pytest.raises(ValueError, match="objective"):
        LearnedSettings(objective="evidence")


def test_prior_on_eta_pulls_the_learned_weights_to_its_centre():
    from rgbdpose.regression import angles_to_targets

    """A prior τ‖η − η₀‖²: τ = 0 is the plain objective to the bit; a large τ holds η at η₀; between,
    η lies between the free optimum and η₀. The penalised objective's gradient in the logits is
    checked against finite differences."""
    g = torch.Generator().manual_seed(2)
    n = 40
    V = angles_to_targets(torch.rand(n, generator=g, dtype=torch.float64) * 360)
    K = _rbf(torch.cat([V, 0.3 * torch.randn(n, 2, generator=g, dtype=torch.float64)], 1), 1.0)
    G = _rbf(torch.randn(n, 3, generator=g, dtype=torch.float64), 1.0)  # no pose in it
    groups = torch.tensor([0, 1] * (n // 2))
    eta0 = torch.tensor([0.4, 0.6], dtype=torch.float64)
    kw = dict(n_kernels=2, alpha=0.01, learn_alpha=False, learn_scales=False, steps=50, optimizer="lbfgs",
              loss="cosine")
    free = learn_hyperparameters(lambda s: [K, G], V, LeaveGroupsOut(groups), LearningOptions(**kw))
    same = learn_hyperparameters(lambda s: [K, G], V, LeaveGroupsOut(groups), LearningOptions(prior=(eta0, 0.0), **kw))
    assert same.weights.tolist() == free.weights.tolist() and same.history["loss"] == free.history["loss"]
    held = learn_hyperparameters(lambda s: [K, G], V, LeaveGroupsOut(groups),
                                 LearningOptions(prior=(eta0, 1e6), init_weights=eta0, **kw))
    assert torch.allclose(held.weights, eta0, atol=1e-4)
    mid = learn_hyperparameters(lambda s: [K, G], V, LeaveGroupsOut(groups),
                                LearningOptions(prior=(eta0, 0.3), init_weights=eta0, **kw))
    assert float(free.weights[1]) < float(mid.weights[1]) < float(eta0[1])

    def penalised(logits):
        from rgbdpose.regression.weighting.objectives import heldout_loss

        w = torch.softmax(logits, 0)
        fit = heldout_loss(LeaveGroupsOut(groups).kernel_residuals(w[0] * K + w[1] * G, V, 0.01), V, "cosine")
        return fit + 0.3 * (w - eta0).square().sum()

    assert torch.autograd.gradcheck(penalised, (torch.tensor([0.1, -0.2], dtype=torch.float64, requires_grad=True),))
    # what the learner minimised is that function: its last recorded objective, at the returned η
    assert mid.history["loss"][-1] == pytest.approx(float(penalised(mid.weights.log())), rel=1e-9)
