"""``run_evaluation``: re-predict a finished run's test split (or another one) from its saved
models, into the run's own ``eval/`` folder."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Callable

import torch
from tqdm.auto import tqdm

from rgbdpose.atomic import write_text
from rgbdpose.cache import StageCache
from rgbdpose.config import Config, to_yaml
from rgbdpose.data import RGBDObjectDataset, load_symmetry
from rgbdpose.embedding.category import CategoryEmbedding
from rgbdpose.errors import ExperimentError
from rgbdpose.features.descriptors import FeatureSet
from rgbdpose.kernels.stage import ImageKernels
from rgbdpose.regression.registry import spec
from rgbdpose.regression.pose import PoseRegressor

from .artifacts import FEATURES_VERSION, eval_dir, load_checkpoint, write_results
from .environment import Timer, apply_threads, resolve_device
from .fitting import kernel_weights
from .inputs import cnn_inputs, eval_groups, load_features, open_dataset, resolve_data_root
from .results import GroupResult, Labels
from .summary import compute_metrics

__all__ = ["run_evaluation"]

log = logging.getLogger("rgbdpose")


def _predict_group(ckpt: dict, test: FeatureSet, test_ds: RGBDObjectDataset, idx: list[int], cfg: Config,
                   device, timer: Timer, group: str) -> GroupResult:
    """Every saved method of ``cfg.methods`` on one group's test images."""
    embedding = None if ckpt.get("embedding") is None else CategoryEmbedding.from_state(ckpt["embedding"])
    res = GroupResult(group, Labels.of(test))
    kernels = None
    for m, state in ckpt["methods"].items():
        if m not in cfg.methods:
            continue
        key = spec(m).key
        with timer("predict"):
            if spec(m).regressor.name == "cnn":
                from rgbdpose.baselines import from_state, predict_cnn

                res.predictions[key] = predict_cnn(from_state(state), cnn_inputs(test_ds, idx, cfg), device=str(device))
                continue
            reg = PoseRegressor.from_state(state)
            if kernels is None:
                kernels = ImageKernels.from_state(ckpt["kernels"], embedding)
            res.predictions[key] = reg.predict(test, kernels)
        if reg.weights_ is not None:
            res.weights[key] = kernel_weights(reg)
    return res


def _trained_n(run_dir: Path) -> int:
    """n_train of the training run's metrics (read only), 0 when it has none."""
    trained = run_dir / "metrics.json"
    if not trained.is_file():
        return 0
    return json.loads(trained.read_text()).get("protocol", {}).get("n_train", 0)


def run_evaluation(run_dir: Path, cfg: Config, echo: Callable[[str], None] = print) -> dict:
    """Re-predict a finished run's test split (or another one) from its saved models.

    Writes ``config.yaml``, ``metrics.json`` and ``predictions.csv`` into
    :func:`rgbdpose.experiment.artifacts.eval_dir` and never changes a file that training wrote.

    Returns:
        The evaluation's metrics dict.
    """
    threads_before = torch.get_num_threads()
    try:
        return _evaluate(Path(run_dir), cfg, echo)
    finally:
        torch.set_num_threads(threads_before)


def _evaluate(run_dir: Path, cfg: Config, echo: Callable[[str], None]) -> dict:
    model_dir = run_dir / "models"
    if not model_dir.is_dir():
        raise ExperimentError(f"{run_dir} holds no models/ folder: is it a finished train.py run?")
    timer = Timer()
    device = resolve_device(cfg.device)
    apply_threads(cfg.threads)
    root = resolve_data_root(cfg, timer, cfg.progress)
    test_ds = open_dataset(cfg, root, cfg.data.test_videos)
    if len(test_ds) == 0:
        raise ExperimentError(f"no test images (videos {list(cfg.data.test_videos)}) under {root}")
    feat_cache = StageCache(cfg.data.cache_dir, "features", FEATURES_VERSION)
    results = []
    groups = eval_groups(test_ds, cfg.data.model_level)
    for group in tqdm(sorted(groups), desc="categories", disable=not cfg.progress):
        path = model_dir / f"{group}.pt"
        if not path.is_file():
            log.warning("no saved model for %s in %s: skipped", group, model_dir)
            continue
        ckpt = load_checkpoint(path)
        with timer("features"):
            test, _ = load_features(test_ds, groups[group], f"{group}-test", cfg, feat_cache, device)
        results.append(_predict_group(ckpt, test, test_ds, groups[group], cfg, device, timer, group))
    if not results:
        raise ExperimentError(f"none of the test groups has a saved model in {model_dir}")
    timing = {k: round(v, 3) for k, v in timer.seconds.items()}
    metrics = compute_metrics(results, cfg, load_symmetry(root), _trained_n(run_dir), len(test_ds), timing)
    out = eval_dir(run_dir, cfg.data.test_videos)
    write_text(out / "config.yaml", to_yaml(cfg))
    write_results(out, results, metrics)
    from rgbdpose import report

    echo(report.format_table(metrics))
    echo(f"evaluation in {out}: metrics.json, predictions.csv, config.yaml")
    return metrics
