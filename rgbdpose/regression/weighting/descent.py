"""The descents learned MKL runs: Adam with a learning-rate schedule, and L-BFGS with a barrier.

Both take a list of unconstrained parameters, a closure giving the loss, and a ``record`` callback
for the history; the objectives are :mod:`rgbdpose.regression.weighting.objectives`, the learning
problems :mod:`rgbdpose.regression.weighting.learned`.
"""

from __future__ import annotations

import math
from typing import Callable

import torch
from torch import Tensor

__all__ = ["ADAM_LR", "adam_descent", "check_schedule", "lbfgs_descent"]

#: Adam's learning rate in the Python API (``optimizer="adam"``; a run uses L-BFGS, which takes none).
ADAM_LR = 0.05


def check_schedule(steps: object, lr: object, alpha: object) -> None:
    if not isinstance(steps, int) or steps < 0:
        raise ValueError(f"expected steps as an int >= 0, got {steps!r}")
    if not (isinstance(lr, (int, float)) and lr > 0):
        raise ValueError(f"expected lr > 0, got {lr!r}")
    if not (isinstance(alpha, (int, float)) and math.isfinite(alpha) and alpha > 0):
        raise ValueError(f"expected alpha > 0, got {alpha!r}")


def adam_descent(
    params: list[Tensor], loss_fn: Callable[[], Tensor], record: Callable[[Tensor, float], None],
    steps: int, lr: float, max_lr_drops: int,
) -> None:
    """``steps`` Adam steps on ``loss_fn``, calling ``record`` at each of the ``steps`` + 1 finite evaluations.

    A non-finite loss (or a failed solve) undoes the last step and restarts Adam at a tenth of
    the learning rate; the parameters are left at the last finite evaluation.
    """
    opt = torch.optim.Adam(params, lr=lr)
    good = [p.detach().clone() for p in params]
    cur_lr, drops, step, evaluated = lr, 0, 0, False
    while True:
        opt.zero_grad(set_to_none=True)
        failure = None
        try:
            loss = loss_fn()
            finite = bool(torch.isfinite(loss))
        except (ValueError, torch.linalg.LinAlgError) as err:
            finite, failure = False, err
        if not finite:
            if not evaluated:
                # at the start no step can be undone: say why (a bad argument is not a divergence)
                why = f": {type(failure).__name__}: {failure}" if failure is not None else ""
                raise FloatingPointError(f"learn_hyperparameters: the initial held-out loss is not finite{why}") from failure
            drops += 1
            if drops > max_lr_drops:
                raise FloatingPointError(
                    f"learn_hyperparameters diverged at step {step} after {max_lr_drops} learning-rate drops"
                )
            with torch.no_grad():
                for p, g in zip(params, good):
                    p.copy_(g)
            cur_lr *= 0.1
            opt = torch.optim.Adam(params, lr=cur_lr)
            continue
        good = [p.detach().clone() for p in params]
        evaluated = True
        record(loss, cur_lr)
        if step == steps:
            return
        loss.backward()
        opt.step()
        step += 1


#: The loss an L-BFGS line search sees where the held-out loss is not finite or the solve fails:
#: far above any finite held-out loss of unit-circle targets (the cosine loss is at most 2), so
#: the search steps back.
_LBFGS_BARRIER = 1e30


def lbfgs_descent(params: list[Tensor], loss_fn: Callable[[], Tensor], record: Callable[[Tensor, float], None],
                   max_iter: int) -> None:
    """L-BFGS with a strong-Wolfe line search (Nocedal & Wright 2006, Alg. 7.4 and 3.5; torch's
    ``torch.optim.LBFGS``) on ``loss_fn``, at most ``max_iter`` iterations, until the gradient or
    the step is below tolerance. ``record`` sees every finite evaluation, and once more the
    returned parameters (so the history ends where the parameters are)."""
    opt = torch.optim.LBFGS(params, lr=1.0, max_iter=max_iter, max_eval=max(2, int(max_iter * 1.25)),
                            tolerance_grad=1e-9, tolerance_change=1e-12, history_size=10,
                            line_search_fn="strong_wolfe")
    evaluated = False

    def closure():
        nonlocal evaluated
        opt.zero_grad(set_to_none=False)
        try:
            loss = loss_fn()
        except (ValueError, torch.linalg.LinAlgError) as err:
            if not evaluated:
                raise FloatingPointError(f"learn_hyperparameters: the initial held-out loss is not finite: "
                                         f"{type(err).__name__}: {err}") from err
            return torch.tensor(_LBFGS_BARRIER, dtype=torch.float64)
        if not bool(torch.isfinite(loss)):
            if not evaluated:
                raise FloatingPointError("learn_hyperparameters: the initial held-out loss is not finite")
            return torch.tensor(_LBFGS_BARRIER, dtype=torch.float64)
        evaluated = True
        record(loss, 1.0)
        loss.backward()
        return loss.detach()

    opt.step(closure)
    with torch.no_grad():
        record(loss_fn(), 1.0)
