"""mkl-gated-shift: mkl-gated's weights, then one held-out move towards the visual kernel."""

import torch

from rgbdpose.regression import angles_to_targets, targets_to_angles
from rgbdpose.regression.heldout.schemes import LeaveOneOutKernels
from rgbdpose.regression.registry import spec
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.regression.weighting.weightings import (CHANCE_ERROR_DEG, SHIFT_GRID_POINTS, CheckedShiftWeighting,
                                                      GatedWeighting, ShiftWeighting)


def _rbf(X, s=1.0):
    return torch.exp(-torch.cdist(X, X).square() / (2 * s * s))


def _case(n=40, depth_noise=1.5, seed=0):
    g = torch.Generator().manual_seed(seed)
    deg = torch.rand(n, generator=g, dtype=torch.float64) * 360
    V = angles_to_targets(deg)
    K = _rbf(torch.cat([V, 0.25 * torch.randn(n, 2, generator=g, dtype=torch.float64)], 1))
    G = _rbf(torch.cat([V, depth_noise * torch.randn(n, 2, generator=g, dtype=torch.float64)], 1))
    return V, K, G


def _loo_error(K, G, V, eta, alpha):
    """Mean leave-one-out angular error (degrees) of kernel ridge on eta K + (1 - eta) G, by refitting
    without each image in turn (an independent reference for the library's closed-form paths)."""
    C = eta * K + (1 - eta) * G
    n = len(V)
    errs = []
    for i in range(n):
        keep = torch.tensor([j for j in range(n) if j != i])
        a = torch.linalg.solve(C[keep][:, keep] + alpha * torch.eye(n - 1, dtype=C.dtype), V[keep])
        p = C[i, keep] @ a
        d = (targets_to_angles(p[None]) - targets_to_angles(V[i : i + 1])) % 360
        errs.append(float(torch.minimum(d, 360 - d)))
    return sum(errs) / n


def test_moves_towards_the_better_kernel_by_the_reference_rule_and_not_below_the_threshold():
    V, K, G = _case()
    held, alpha = LeaveOneOutKernels(K, G), 0.05
    settings = RegressionSettings(shift_threshold_deg=0.5)
    w_gated, _ = GatedWeighting().choose(held, V, alpha, settings)
    assert bool((w_gated > 0).all())  # both kernels pass the gate: the rule has something to do
    grid = torch.linspace(0, 1, SHIFT_GRID_POINTS, dtype=torch.float64)
    ref = torch.tensor([_loo_error(K, G, V, float(e), alpha) for e in grid])
    eta_f = float(w_gated[0])
    i = int(torch.argmin(ref))
    assert float(ref[-1]) < float(ref[0]) and float(grid[i]) > eta_f  # RGB is the better kernel, η* towards it
    gain = _loo_error(K, G, V, eta_f, alpha) - float(ref[i])
    assert gain > 0.5
    w, info = ShiftWeighting().choose(held, V, alpha, settings)
    assert info["shifted"] and info["eta_star"] == float(grid[i])
    torch.testing.assert_close(w, torch.tensor([float(grid[i]), 1 - float(grid[i])], dtype=torch.float64))
    assert abs(info["heldout_error_f"] - info["heldout_error_star"] - gain) < 1e-6
    # a threshold above the gain: mkl-gated's weights, unchanged
    w_stay, info = ShiftWeighting().choose(held, V, alpha, RegressionSettings(shift_threshold_deg=gain + 0.01))
    assert not info["shifted"] and torch.equal(w_stay, w_gated)


def test_never_moves_towards_the_depth_kernel():
    V, K, G = _case()
    held = LeaveOneOutKernels(G, K)  # the informative kernel now in the depth slot
    settings = RegressionSettings(shift_threshold_deg=0.0)
    w_gated, _ = GatedWeighting().choose(held, V, 0.05, settings)
    grid = torch.linspace(0, 1, SHIFT_GRID_POINTS, dtype=torch.float64)
    ref = torch.tensor([_loo_error(G, K, V, float(e), 0.05) for e in grid])
    assert bool((w_gated > 0).all()) and float(grid[int(torch.argmin(ref))]) < float(w_gated[0])
    w, info = ShiftWeighting().choose(held, V, 0.05, settings)
    assert not info["shifted"] and torch.equal(w, w_gated)


def test_the_gate_closing_is_mkl_gated_and_the_registry_row():
    V, K, _ = _case()
    g = torch.Generator().manual_seed(5)
    noise = _rbf(torch.randn(len(V), 4, generator=g, dtype=torch.float64))
    held = LeaveOneOutKernels(K, noise)
    w, info = ShiftWeighting().choose(held, V, 0.05, RegressionSettings(shift_threshold_deg=0.0))
    assert w.tolist() == [1.0, 0.0] and not info["shifted"]
    row = spec("mkl-gated-shift")
    assert isinstance(row.weighting, ShiftWeighting) and row.weighting.reads_heldout(RegressionSettings())
    assert row.key == "MKL-gated-shift" and not row.default


def test_checked_shift_keeps_a_closure_only_below_chance_by_the_margin():
    """mkl-checked-shift: the closure stands iff the kept kernel's held-out error (the refitting
    leave-one-out reference) is below 90 - margin; otherwise the F-measure's weights come back."""
    V, K, _ = _case()
    g = torch.Generator().manual_seed(5)
    noise = _rbf(torch.randn(len(V), 4, generator=g, dtype=torch.float64))
    held, alpha = LeaveOneOutKernels(K, noise), 0.05
    kept = _loo_error(K, noise, V, 1.0, alpha)
    assert kept < 60.0  # the visual kernel carries the yaw
    no_move = dict(shift_threshold_deg=1e9)
    w, info = CheckedShiftWeighting().choose(held, V, alpha, RegressionSettings(
        gate_chance_margin_deg=CHANCE_ERROR_DEG - kept - 0.01, **no_move))
    assert w.tolist() == [1.0, 0.0] and info["closure_checked"] is True
    assert abs(info["kept_heldout_error"] - kept) < 1e-6
    w, info = CheckedShiftWeighting().choose(held, V, alpha, RegressionSettings(
        gate_chance_margin_deg=CHANCE_ERROR_DEG - kept + 0.01, **no_move))
    assert info["closure_checked"] is False and not info["shifted"]
    base = torch.tensor(info["base_weights"], dtype=torch.float64)
    assert bool((base > 0).all()) and torch.equal(w, base)  # the F-measure's weights, both kernels in
    # the default margin (8 degrees): this visual kernel is far below chance, so mkl-gated's choice
    w, _ = CheckedShiftWeighting().choose(held, V, alpha)
    assert w.tolist() == [1.0, 0.0]


def test_checked_shift_is_gated_shift_where_the_gate_keeps_both():
    V, K, G = _case()
    held = LeaveOneOutKernels(K, G)
    settings = RegressionSettings(shift_threshold_deg=0.5)
    w_shift, info_shift = ShiftWeighting().choose(held, V, 0.05, settings)
    w, info = CheckedShiftWeighting().choose(held, V, 0.05, settings)
    assert info["closure_checked"] is None and info["shifted"] == info_shift["shifted"]
    assert torch.equal(w, w_shift)
    row = spec("mkl-checked-shift")
    assert isinstance(row.weighting, CheckedShiftWeighting) and row.weighting.reads_heldout(RegressionSettings())
    assert row.key == "MKL-checked-shift" and not row.default
