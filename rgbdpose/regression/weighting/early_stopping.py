"""A guard against fitting the held-out objective itself: a monitor split and early stopping.

Learning many kernel hyperparameters (one bandwidth per embedding dimension) on the held-out
loss of a few hundred images can fit that loss rather than the pose (Ober, Rasmussen & van der
Wilk, "The promises and pitfalls of deep kernel learning", UAI 2021, show this for kernels
learned on the marginal likelihood; the held-out loss is no safer with enough parameters).
Two guards, usable together:

* **A monitor split** (:func:`sector_monitor_mask`): the held-out images whose pose lies in
  every other angular sector are taken out of the objective. The ridge fits are unchanged
  (a held-out image's label never enters its own prediction), so the monitor images' loss is
  the loss of predictions the optimiser never scored. Sectors rather than random images,
  because neighbouring turntable frames are near-duplicates (docs/method.md §6): a random
  monitor image would have its twin in the objective.
* **Early stopping** on the monitor loss (:func:`guarded_descent`): the parameters of the
  evaluation with the lowest monitor loss are returned, and the descent stops after
  ``patience`` evaluations without a new best (Prechelt, "Early stopping - but when?", in
  Neural Networks: Tricks of the Trade, 1998).
* **Weight decay toward the start** is the caller's penalty term (it knows the start); the
  history records it apart from the objective.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor

from rgbdpose.regression.weighting.learned import adam_descent, heldout_loss
from rgbdpose.regression.settings import GuardSettings

__all__ = ["GuardSettings", "sector_monitor_mask", "monitor_mask", "check_monitor", "split_loss", "guarded_descent", "GuardedResult"]


def sector_monitor_mask(poses: Tensor, n_sectors: int = 8, offset: float = 0.0) -> Tensor:
    """``(n,)`` bool: the images whose pose falls in an odd-numbered sector of ``n_sectors``.

    Sector ``s`` holds the poses in ``[offset + s w, offset + (s + 1) w)`` degrees,
    ``w = 360 / n_sectors``; the odd sectors are the monitor, the even ones the objective.

    Example:
        >>> sector_monitor_mask(torch.tensor([10.0, 60.0, 100.0, 350.0]), 4).tolist()
        [False, False, True, True]
    """
    if isinstance(n_sectors, bool) or not isinstance(n_sectors, int) or n_sectors < 2:
        raise ValueError(f"expected n_sectors as an int >= 2, got {n_sectors!r}")
    p = torch.as_tensor(poses, dtype=torch.float64)
    sector = torch.floor(torch.remainder(p - float(offset), 360.0) / (360.0 / n_sectors)).long()
    return (sector % 2) == 1


def monitor_mask(poses: Tensor, settings: GuardSettings) -> Tensor | None:
    """The monitor split of ``settings`` (every other of its ``monitor_sectors``), or None without one."""
    return sector_monitor_mask(poses, settings.monitor_sectors) if settings.monitor_sectors else None


def check_monitor(monitor: Tensor | None, n: int) -> None:
    """A monitor mask is None or ``(n,)`` bool with images on both sides."""
    if monitor is None:
        return
    if monitor.shape != (n,) or monitor.dtype != torch.bool:
        raise ValueError(f"expected monitor as a bool tensor of shape ({n},), got {monitor.dtype} {tuple(monitor.shape)}")
    if bool(monitor.all()) or not bool(monitor.any()):
        raise ValueError("expected a monitor split with images on both sides, got all or none")


def split_loss(residuals: Tensor, V: Tensor, monitor: Tensor | None, loss: str) -> tuple[Tensor, Tensor | None]:
    """The held-out loss over the images outside ``monitor`` (the objective) and, detached, inside it.

    Without a monitor: the loss over every image, and None.
    """
    if monitor is None:
        return heldout_loss(residuals, V, loss), None
    m = monitor.to(residuals.device)
    return heldout_loss(residuals[~m], V[~m], loss), heldout_loss(residuals[m].detach(), V[m], loss)


@dataclass
class GuardedResult:
    """What :func:`guarded_descent` returns: the history, and where it stopped and chose."""

    history: dict
    best_step: int
    stopped_step: int


class _Stop(Exception):
    pass


def guarded_descent(
    params: list[Tensor],
    evaluate: Callable[[], tuple[Tensor, Tensor | None, Tensor]],
    snapshot: Callable[[], dict],
    settings: GuardSettings,
) -> GuardedResult:
    """Adam on ``objective + penalty``, early-stopped on the monitor loss; ``params`` end at the choice.

    Args:
        params: the unconstrained tensors being learned (updated in place).
        evaluate: returns ``(objective, monitor or None, penalty)`` at the current parameters;
            the objective and the penalty carry the graph, the monitor need not.
        snapshot: the learned quantities at the current parameters as plain values (lists,
            floats), recorded per evaluation under their keys.
        settings: :class:`GuardSettings` (steps, lr, patience).

    Returns:
        :class:`GuardedResult`. ``history`` holds per evaluation ``"objective"`` (the loss the
        optimiser sees, penalty excluded), ``"penalty"``, ``"monitor"`` (None entries without a
        monitor), ``"lr"`` and every key of ``snapshot``. With a monitor the parameters are left
        at the evaluation of lowest monitor loss (``best_step``), else at the last one.
    """
    history: dict[str, list] = {"objective": [], "penalty": [], "monitor": [], "lr": []}
    state = {"monitor": None, "penalty": 0.0, "objective": None, "best": None, "best_step": 0, "since": 0}

    def loss_fn() -> Tensor:
        objective, monitor, penalty = evaluate()
        state["objective"] = float(objective.detach())
        state["penalty"] = float(penalty.detach())
        state["monitor"] = None if monitor is None else float(monitor.detach())
        return objective + penalty

    def record(_loss: Tensor, lr_now: float) -> None:
        step = len(history["objective"])
        history["objective"].append(state["objective"])
        history["penalty"].append(state["penalty"])
        history["monitor"].append(state["monitor"])
        history["lr"].append(lr_now)
        for k, v in snapshot().items():
            history.setdefault(k, []).append(v)
        m = state["monitor"]
        if m is None:
            state["best_step"] = step
            return
        if state["best"] is None or m < state["best"][0]:
            state["best"] = (m, [p.detach().clone() for p in params])
            state["best_step"], state["since"] = step, 0
            return
        state["since"] += 1
        if settings.patience is not None and state["since"] >= settings.patience:
            raise _Stop

    try:
        adam_descent(params, loss_fn, record, settings.steps, float(settings.lr), settings.max_lr_drops)
    except _Stop:
        pass
    if state["best"] is not None:
        with torch.no_grad():
            for p, b in zip(params, state["best"][1]):
                p.copy_(b)
    stopped = len(history["objective"]) - 1
    history["best_step"] = state["best_step"]
    history["stopped_step"] = stopped
    return GuardedResult(history=history, best_step=state["best_step"], stopped_step=stopped)
