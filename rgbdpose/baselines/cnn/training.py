"""Training CNN-RGBD: the training loop and the learning-rate sweep.

Adam, linear warm-up then cosine decay, the loss ``1 − cos(Δθ)`` on the normalised output, and
yaw-preserving augmentation (:class:`.augment.RGBDAugmentation`). Everything random comes from
the settings' seed, so a CPU fit is repeatable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from ...evaluation.metrics import pose_accuracy
from .augment import RGBDAugmentation
from .network import PoseCNN, check_crops, predict_cnn, resolve_device
from .settings import CNNSettings

__all__ = ["train_cnn", "lr_sweep"]


def _as_poses(poses, n: int) -> np.ndarray:
    p = np.asarray(poses.detach().cpu() if isinstance(poses, torch.Tensor) else poses, dtype=np.float64)
    if p.shape != (n,):
        raise ValueError(f"expected poses_deg of shape ({n},) to match x, got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("poses_deg has non-finite values")
    return p


def train_cnn(x: torch.Tensor, poses_deg, settings: CNNSettings = CNNSettings(), *, device="cpu",
              progress: bool = False, num_threads: int | None = None) -> tuple[PoseCNN, dict]:
    """Train a :class:`PoseCNN` from scratch on pose-labelled crops.

    Adam with L2 weight decay, a linear warm-up over the first ``settings.warmup`` fraction of
    the steps then cosine decay to 0, batches drawn with replacement across epochs (a seeded
    permutation per epoch), and the loss ``1 − cos(θ̂ − θ)``, i.e. ``1 − v̂·v`` with ``v̂`` the
    normalised output. With ``settings.augment``, batches get random shifts, RGB
    brightness/contrast jitter, depth noise and extra depth holes (:class:`RGBDAugmentation`,
    kornia ops on ``device``); never flips or in-plane rotations, which would change the yaw.

    Deterministic on CPU for a given seed: all randomness comes from ``settings.seed``; the
    global RNG state is restored afterwards.

    Args:
        x: (N, C, H, W) float crops, e.g. from :func:`prepare_rgbd`.
        poses_deg: (N,) yaw in degrees.
        settings: the training settings (:class:`CNNSettings`).
        device: "cpu", "cuda" or a torch.device.
        progress: show a tqdm bar.
        num_threads: CPU threads for this call only (restored afterwards); None = leave
            torch's setting. On a busy 2-core machine 1 thread can be several times faster
            than 2 (threads spin-wait on each other).

    Returns:
        ``(model, history)``: the model in eval mode on ``device``; history has ``loss`` and
        ``lr`` per step.
    """
    check_crops(x)
    p = _as_poses(poses_deg, x.shape[0])
    if not isinstance(settings, CNNSettings):
        raise TypeError(f"expected settings as a CNNSettings, got {type(settings).__name__}")
    dev = resolve_device(device)
    th = torch.from_numpy(np.deg2rad(p)).float()
    target = torch.stack([th.cos(), th.sin()], dim=1).to(dev)
    if num_threads is not None and (not isinstance(num_threads, int) or num_threads < 1):
        raise ValueError(f"expected num_threads to be None or an int >= 1, got {num_threads!r}")
    old_threads = torch.get_num_threads()
    if num_threads is not None:
        torch.set_num_threads(num_threads)
    try:
        return _train_loop(x.detach().float().to(dev), target, dev, settings, progress)
    finally:
        torch.set_num_threads(old_threads)


def _lr_factor(steps: int, warmup: float):
    """The schedule: linear warm-up over ``warmup * steps`` steps, then cosine decay to 0."""
    n_warm = int(round(warmup * steps))

    def factor(step: int) -> float:
        if step < n_warm:
            return (step + 1) / n_warm
        t = (step - n_warm) / max(steps - n_warm, 1)
        return 0.5 * (1.0 + math.cos(math.pi * t))

    return factor


def _train_loop(xs: torch.Tensor, target: torch.Tensor, dev: torch.device, s: CNNSettings,
                progress: bool) -> tuple[PoseCNN, dict]:
    """:func:`train_cnn`'s optimisation, on checked inputs already on ``dev``, under a forked RNG."""
    history: dict = {"loss": [], "lr": []}
    n = xs.shape[0]
    rng_devices = [dev.index if dev.index is not None else torch.cuda.current_device()] if dev.type == "cuda" else []
    with torch.random.fork_rng(devices=rng_devices):
        torch.manual_seed(s.seed)
        gen = torch.Generator().manual_seed(s.seed + 1)
        model = PoseCNN(xs.shape[1], width=s.width).to(dev)
        opt = torch.optim.Adam(model.parameters(), lr=s.lr, weight_decay=s.weight_decay)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_factor(s.steps, s.warmup))
        aug = RGBDAugmentation(tuple(xs.shape[-2:]), xs.shape[1], s.max_shift).to(dev) if s.augment else None
        bs = min(s.batch_size, n)
        order = torch.randperm(n, generator=gen)
        pos = 0
        it = range(s.steps)
        if progress:
            from tqdm.auto import tqdm

            it = tqdm(it, desc="cnn", leave=False)
        for step in it:
            model.train()
            if pos + bs > n:
                order, pos = torch.randperm(n, generator=gen), 0
            idx = order[pos : pos + bs].to(dev)
            pos += bs
            xb = xs[idx]
            if aug is not None:
                xb = aug(xb)
            loss = (1.0 - (model(xb) * target[idx]).sum(dim=1)).mean()
            if not torch.isfinite(loss):
                raise FloatingPointError(f"train_cnn: non-finite loss {loss.item()} at step {step} (lr={s.lr}); "
                                         "lower the learning rate")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            history["lr"].append(opt.param_groups[0]["lr"])
            sched.step()
            history["loss"].append(float(loss.detach()))
    model.eval()
    return model, history


def lr_sweep(x: torch.Tensor, poses_deg, groups, lr_grid: Sequence[float] = (3e-3, 1e-3, 3e-4),
             settings: CNNSettings = CNNSettings(), **train_kwargs) -> tuple[float, dict[float, float]]:
    """Pick the learning rate on held-out training groups, never on test data.

    Leave-one-group-out over ``groups`` (e.g. the training video ids): for every group g,
    train on all other groups and score the mean pose accuracy on g. With training videos
    1 and 4 this is the cross-elevation scheme of the kernel methods: train on 1 → score on
    4 and train on 4 → score on 1. A learning rate's score is the mean over folds; every
    lr uses the same settings (seed, steps, ...) and folds, and ties go to the earlier entry
    of ``lr_grid``.

    Args:
        x: (N, C, H, W) training crops only.
        poses_deg: (N,) yaw in degrees.
        groups: (N,) int group id of each crop; at least two distinct groups.
        lr_grid: learning rates to try.
        settings: the :class:`CNNSettings` of every fold (its ``lr`` is replaced).
        **train_kwargs: :func:`train_cnn`'s other options (device, num_threads, progress).

    Returns:
        ``(best_lr, scores)`` with ``scores = {lr: mean held-out accuracy in percent}``.
    """
    check_crops(x)
    n = x.shape[0]
    p = _as_poses(poses_deg, n)
    g = np.asarray(groups.cpu() if isinstance(groups, torch.Tensor) else groups)
    if g.shape != (n,):
        raise ValueError(f"expected groups of shape ({n},) to match x, got {g.shape}")
    uniq = np.unique(g)
    if uniq.size < 2:
        raise ValueError(f"lr_sweep needs at least two groups to hold one out, got {uniq.tolist()}")
    lrs = [float(v) for v in lr_grid]
    if not lrs or any(not v > 0 for v in lrs):
        raise ValueError(f"expected a non-empty lr_grid of positive numbers, got {list(lr_grid)}")
    scores: dict[float, float] = {}
    for lr in lrs:
        fold_acc = []
        for held in uniq:
            tr = torch.from_numpy(np.flatnonzero(g != held))
            va = np.flatnonzero(g == held)
            model, _ = train_cnn(x[tr], p[tr.numpy()], settings.replace(lr=lr), **train_kwargs)
            fold_acc.append(float(pose_accuracy(predict_cnn(model, x[torch.from_numpy(va)]), p[va]).mean()))
        scores[lr] = float(np.mean(fold_acc))
    best = max(lrs, key=lambda v: (scores[v], -lrs.index(v)))
    return best, scores
