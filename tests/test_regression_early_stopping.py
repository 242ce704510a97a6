"""The guard: the sector monitor split and early stopping of the descent on a toy problem."""

import pytest
import torch

from rgbdpose.regression.weighting.early_stopping import GuardSettings, guarded_descent, sector_monitor_mask
from rgbdpose.settings import SettingsError


def test_sector_mask_alternates_and_wraps():
    poses = torch.tensor([0.0, 44.9, 45.0, 89.0, 90.0, 359.0, -1.0, 405.0])
    assert sector_monitor_mask(poses, 8).tolist() == [False, False, True, True, False, True, True, True]
    assert sector_monitor_mask(poses, 8, offset=45.0).tolist() == [True, True, False, False, True, False, False, False]
    with pytest.raises(ValueError, match="n_sectors"):
        sector_monitor_mask(poses, 1)


def test_settings_are_checked():
    with pytest.raises(SettingsError, match="patience"):
        GuardSettings(patience=0)
    with pytest.raises(SettingsError, match="loss"):
        GuardSettings(loss="l1")
    with pytest.raises(SettingsError, match="monitor_sectors"):
        GuardSettings(monitor_sectors=1)


def _toy(patience, steps=60):
    # the objective pulls x to 3, the monitor is best at x = 1: it passes its minimum at step ~k
    x = torch.zeros((), dtype=torch.float64, requires_grad=True)

    def evaluate():
        return (x - 3.0) ** 2, ((x - 1.0) ** 2).detach(), 0.0 * x

    return x, guarded_descent([x], evaluate, lambda: {"x": float(x.detach())}, GuardSettings(steps=steps, lr=0.1,
                                                                                             patience=patience))


def test_stops_after_patience_and_returns_the_best_monitor_parameters():
    x, res = _toy(patience=5)
    h = res.history
    best = min(range(len(h["monitor"])), key=lambda i: h["monitor"][i])
    assert res.best_step == best == h["best_step"]
    assert res.stopped_step == best + 5 < 60
    assert float(x.detach()) == pytest.approx(h["x"][best])
    assert len(h["objective"]) == len(h["monitor"]) == len(h["x"]) == res.stopped_step + 1
    # the objective was still falling when the monitor said stop
    assert h["objective"][res.stopped_step] < h["objective"][best]


def test_without_patience_runs_every_step_but_returns_the_best():
    x, res = _toy(patience=None, steps=40)
    assert res.stopped_step == 40
    assert float(x.detach()) == pytest.approx(res.history["x"][res.best_step])


def test_without_monitor_ends_at_the_last_step():
    x = torch.zeros((), dtype=torch.float64, requires_grad=True)
    res = guarded_descent([x], lambda: ((x - 3.0) ** 2, None, 0.0 * x), lambda: {}, GuardSettings(steps=10, lr=0.1))
    assert res.best_step == res.stopped_step == 10
    assert res.history["monitor"] == [None] * 11
