"""The strategies a registry row carries: each weighting, search and regressor against the functions
and estimators it stands for."""

import pytest
import torch

from rgbdpose.methods import REGISTRY, spec
from rgbdpose.regression import KernelRidge, MultiKernelRidge, NearestPose, angles_to_targets
from rgbdpose.regression.mkl import CLOSED_FORM_WEIGHTS, combine_kernels, m_measure_weights
from rgbdpose.regression.strategies import (ClosedFormWeighting, FixedWeighting, JointWeighting, KernelRidgeFit,
                                            MMeasureWeighting, MultiKernelRidgeFit, NearestPoseFit, Weighting,
                                            heldout_path)


def _kernels(n=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    th = torch.rand(n, generator=g, dtype=torch.float64) * 360
    V = angles_to_targets(th)
    feats = [torch.cat([V, 0.3 * torch.randn(n, d, generator=g, dtype=torch.float64)], 1) for d in (3, 6)]
    K, G = (torch.exp(-torch.cdist(f, f).square()) for f in feats)
    return K, G, V


def test_registry_rows_hold_strategy_objects():
    for m in REGISTRY:
        assert isinstance(m.weights, Weighting), m.name
        if m.kernels:
            assert m.search is not None and m.regressor.model is not None, m.name
    assert spec("mkr").weighting == "joint" and isinstance(spec("mkr").regressor, MultiKernelRidgeFit)
    assert [m.key for m in REGISTRY if m.baseline] == ["gsGB"]


@pytest.mark.parametrize("name", ["f-measure", "average", "centered-alignment"])
def test_closed_form_weighting_is_its_function(name):
    K, G, V = _kernels()
    want = CLOSED_FORM_WEIGHTS[name]([K, G], V, 0.01, None, 0)
    torch.testing.assert_close(ClosedFormWeighting(name).weights(K, G, V, 0.01, None), want)


def test_fixed_joint_and_m_measure_weights():
    K, G, V = _kernels()
    assert FixedWeighting((1.0, 0.0)).weights(K, G, V, 0.01, None).tolist() == [1.0, 0.0]
    assert JointWeighting().weights(K, G, V, 0.01, None) is None
    # leave-one-out M-measure at the configured λ, as the weight function computes it
    torch.testing.assert_close(MMeasureWeighting().weights(K, G, V, 0.01, None),
                               m_measure_weights([K, G], V, alpha=0.01, cv="loo"), rtol=1e-6, atol=1e-8)


def test_candidate_errors_of_fixed_weights_are_the_combined_path():
    K, G, V = _kernels()
    rel = torch.tensor([1e-3, 1e-1])
    err, ws = FixedWeighting((0.5, 0.5)).candidate_errors(K, G, V, None, rel, 0.01)
    Kc = combine_kernels([K, G], torch.tensor([0.5, 0.5], dtype=torch.float64))
    pred = heldout_path(Kc, None, V, rel * float(torch.diagonal(Kc).mean()))
    assert len(err) == len(ws) == 2 and err[0] != err[1]
    assert pred.shape == (2, *V.shape)


def test_regressor_fits_are_their_estimators():
    K, G, V = _kernels()
    w = torch.tensor([0.3, 0.7], dtype=torch.float64)
    model, alpha = KernelRidgeFit().fit(K, G, V, w, 0.05, None)
    torch.testing.assert_close(model.predict(combine_kernels([K, G], w)),
                               KernelRidge(alpha=0.05).fit(combine_kernels([K, G], w), V).predict(combine_kernels([K, G], w)))
    assert alpha == 0.05
    _, rel_alpha = KernelRidgeFit().fit(K, G, V, w, None, 0.1)  # relative λ: times the mean diagonal
    assert rel_alpha == pytest.approx(0.1 * float(torch.diagonal(combine_kernels([K, G], w)).mean()))
    mkr, _ = MultiKernelRidgeFit().fit(K, G, V, None, 0.05, None)
    torch.testing.assert_close(MultiKernelRidgeFit().predict(mkr, K, G, None),
                               MultiKernelRidge(alpha=0.05).fit([K, G], V).predict([K, G]))
    nn, _ = NearestPoseFit().fit(K, G, V, w, 0.05, None)
    assert isinstance(nn, NearestPose)
    torch.testing.assert_close(NearestPoseFit().predict(nn, K, G, w), V)  # a training image's own pose
