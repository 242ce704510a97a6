"""The run folder's files: model checkpoints, the finished-group markers that resume reads,
``predictions.csv`` and ``metrics.json``, and where eval writes. Every write is atomic."""

from __future__ import annotations

import csv
import io
import logging
import os
from pathlib import Path

import torch

from rgbdpose.atomic import torch_save, write_json, write_text
from rgbdpose.cache import cache_key
from rgbdpose.config import Config, to_container
from rgbdpose.errors import ExperimentError

from .fitting import GroupFit
from .results import GroupResult

__all__ = [
    "FEATURES_VERSION",
    "EMBEDDING_VERSION",
    "KERNELS_VERSION",
    "CHECKPOINT_VERSION",
    "result_key",
    "eval_dir",
    "save_group",
    "load_finished",
    "load_checkpoint",
    "write_results",
]

log = logging.getLogger("rgbdpose")

#: Bump when a stage's code changes its output, so that old caches are not reused.
FEATURES_VERSION = "features-2"  # 2: dHOG through the buffered path (last-bit changes)
EMBEDDING_VERSION = "embedding-1"
KERNELS_VERSION = "kernels-1"  # the raw visual kernels of a kernel stage (ImageKernels.store)
CHECKPOINT_VERSION = 2  # 2: the kernel stage saves its own state; per-method hyperparameters


def result_key(cfg: Config) -> str:
    """Hash of every setting that changes a group's results (not out, progress, report, device, threads)."""
    d = to_container(cfg)
    for k in ("out", "progress", "report", "device", "threads"):
        d.pop(k, None)
    d["versions"] = [FEATURES_VERSION, EMBEDDING_VERSION, CHECKPOINT_VERSION]
    return cache_key(d)


def eval_dir(run_dir: Path, test_videos) -> Path:
    """Where ``eval.py`` writes for these test videos: ``<run>/eval/videos-2`` (``videos-1-4``
    for several). Inside the run, beside what training wrote, which eval never touches.

    Example:
        >>> eval_dir(Path("runs/a"), [1, 4]).as_posix()
        'runs/a/eval/videos-1-4'
    """
    return Path(run_dir) / "eval" / ("videos-" + "-".join(str(int(v)) for v in test_videos))


def save_group(run_dir: Path, fit: GroupFit, run_key: str) -> None:
    """The group's checkpoint (``models/<group>.pt``), then its finished marker
    (``groups/<group>.pt``): a group counts as done only once its model is saved."""
    group = fit.result.group
    if fit.models:
        torch_save(
            run_dir / "models" / f"{group}.pt",
            {"version": CHECKPOINT_VERSION, "group": group, "embedding": fit.embedding, "kernels": fit.kernels,
             "methods": fit.models},
        )
    torch_save(run_dir / "groups" / f"{group}.pt", {"key": run_key, "result": fit.result.to_state()})


def load_finished(run_dir: Path, group: str, run_key: str) -> GroupResult | None:
    """The group's result if an earlier run with the same settings finished it, else None."""
    done = run_dir / "groups" / f"{group}.pt"
    if not done.is_file():
        return None
    try:
        state = torch.load(done, weights_only=True, map_location="cpu")
    except Exception:  # a damaged marker is refitted, never trusted
        return None
    if state.get("key") != run_key:
        return None
    log.info("resume: %s is complete in %s, reused", group, done)
    return GroupResult.from_state(state["result"])


def load_checkpoint(path: Path) -> dict:
    """A group's checkpoint, checked to be of this code's version."""
    ckpt = torch.load(path, weights_only=True, map_location="cpu")
    if ckpt.get("version") != CHECKPOINT_VERSION:
        raise ExperimentError(f"{path} is a checkpoint of version {ckpt.get('version')}, expected {CHECKPOINT_VERSION}")
    return ckpt


def _predictions_csv(results: list[GroupResult]) -> str:
    """The ``predictions.csv`` text; each image's ``path`` absolute (its frame stem), so that it resolves
    from any working folder, not only from where the run was started."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["path", "category", "instance", "video", "true_deg", "method", "pred_deg"])
    for r in results:
        t = r.test
        for key, pred in r.predictions.items():
            for i in range(len(t)):
                w.writerow([os.path.abspath(t.paths[i]), t.categories[i], t.instances[i], int(t.videos[i]), f"{float(t.poses[i]):.3f}",
                            key, f"{pred[i]:.3f}"])
    return buf.getvalue()


def write_results(out_dir: Path, results: list[GroupResult], metrics: dict) -> None:
    """``predictions.csv`` (one row per test image and method) and ``metrics.json``."""
    write_text(out_dir / "predictions.csv", _predictions_csv(results))
    write_json(out_dir / "metrics.json", metrics)
