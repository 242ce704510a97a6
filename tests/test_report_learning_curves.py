"""The guarded-descent history in TensorBoard, read back with tensorboard's EventAccumulator."""

import pytest
import torch
from torch.utils.tensorboard import SummaryWriter

from rgbdpose.regression.weighting.ard import ARDSettings, learn_ard
from rgbdpose.regression.circular import angles_to_targets
from rgbdpose.regression.weighting.early_stopping import GuardSettings, sector_monitor_mask
from rgbdpose.report.learning_curves import log_guarded_history
from tests.test_regression_ard import problem, two_folds


def test_ard_history_reads_back(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    theta, y, v, z = problem(n=16)
    res = learn_ard(two_folds(y, v, z), angles_to_targets(theta), monitor=sector_monitor_mask(theta, 4),
                    settings=ARDSettings(guard=GuardSettings(steps=5, patience=None)))
    with SummaryWriter(str(tmp_path)) as w:
        assert log_guarded_history(w, res.history, "mkl_ard/toy") == 6
    ea = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0, "histograms": 0, "tensors": 0})
    ea.Reload()
    tags = ea.Tags()
    for t in ("objective", "monitor", "alpha", "eta_K"):
        assert f"mkl_ard/toy/{t}" in tags["scalars"]
    # no flat curve (a zero penalty, a constant lr), no mirror image (eta_G = 1 - eta_K), no one-point card
    assert set(res.history["penalty"]) == {0.0} and len(set(res.history["lr"])) == 1
    for t in ("penalty", "lr", "eta_G", "best_step", "stopped_step"):
        assert f"mkl_ard/toy/{t}" not in tags["scalars"]
    assert "mkl_ard/toy/rgb_log_scales" in tags["histograms"]
    obj = ea.Scalars("mkl_ard/toy/objective")
    assert [e.step for e in obj] == list(range(6))
    assert [e.value for e in obj] == pytest.approx(res.history["objective"], rel=1e-6)
    assert [e.value for e in ea.Scalars("mkl_ard/toy/monitor")] == pytest.approx(res.history["monitor"], rel=1e-6)
    (txt,) = ea.Tensors("mkl_ard/toy/stopping/text_summary")
    assert txt.tensor_proto.string_val[0].decode().endswith("stopped at step 5, of 6 evaluations")


def test_rejects_a_history_without_an_objective(tmp_path):
    with SummaryWriter(str(tmp_path)) as w, pytest.raises(ValueError, match="objective"):
        log_guarded_history(w, {"loss": [1.0]}, "x")
