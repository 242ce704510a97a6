"""``run_training``: the per-group loop of a training run, with resume and the gather of
every process's groups under torchrun."""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from rgbdpose.atomic import write_text
from rgbdpose.cache import StageCache
from rgbdpose.config import Config, check_protocol, default_run_dir, to_yaml
from rgbdpose.data import load_symmetry
from rgbdpose.distributed import DistContext, assign_groups
from rgbdpose.errors import ExperimentError
from rgbdpose.profiling import cpu_seconds, profile_trace
from rgbdpose.report.table import format_selection

from .artifacts import EMBEDDING_VERSION, FEATURES_VERSION, KERNELS_VERSION, load_finished, result_key, save_group, write_results
from .environment import Timer, apply_threads, git_commit, machine_info, resolve_device
from .fitting import Caches, process_group
from .inputs import open_datasets, resolve_data_root, split_groups
from .reporting import write_reports
from .summary import compute_metrics

__all__ = ["run_training", "start_run"]


@dataclass
class _Run:
    """What the stages of one training run share."""

    cfg: Config
    ctx: DistContext
    device: torch.device
    run_dir: Path
    commit: str
    timer: Timer
    echo: Callable[[str], None]
    threads: int
    root: Path | None = None


def start_run(cfg: Config, echo: Callable[[str], None]) -> _Run:
    """Seeds, processes, torch's threads, the run folder with its config, and the data root
    (rendered by rank 0)."""
    check_protocol(cfg)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    if cfg.deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
    ctx = DistContext.from_env(resolve_device(cfg.device))
    device = ctx.device_for(resolve_device(cfg.device))
    threads = apply_threads(cfg.threads, ctx.local_world_size)
    if not ctx.is_main:
        echo = lambda *_: None  # noqa: E731 - only rank 0 talks
    run_dir = Path(ctx.broadcast(str(Path(cfg.out) if cfg.out is not None else default_run_dir())))
    run = _Run(cfg, ctx, device, run_dir, git_commit(), Timer(), echo, threads)
    if ctx.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        echo(f"rgbdpose run {run_dir} (commit {run.commit}, device {device}, {ctx.world_size} process(es), "
             f"{threads} thread(s) each)")
        echo(to_yaml(cfg))
        write_text(run_dir / "config.yaml", to_yaml(cfg))
        run.root = resolve_data_root(cfg, run.timer, cfg.progress)
    ctx.barrier()
    if not ctx.is_main:
        run.root = resolve_data_root(cfg, run.timer, False)  # rendered by rank 0: a cache hit
    return run


def _fit_groups(run: _Run, groups: dict, train_ds, test_ds) -> tuple[list, dict]:
    """This process's share of the groups: each reused if finished before, else fitted and saved."""
    cfg = run.cfg
    mine = assign_groups({g: len(v[0]) for g, v in groups.items()}, run.ctx.world_size)[run.ctx.rank]
    caches = Caches(StageCache(cfg.data.cache_dir, "features", FEATURES_VERSION),
                    StageCache(cfg.data.cache_dir, "embeddings", EMBEDDING_VERSION),
                    StageCache(cfg.data.cache_dir, "kernels", KERNELS_VERSION))
    run_key = result_key(cfg)
    results = []
    for group in tqdm(mine, desc="categories", disable=not (cfg.progress and run.ctx.is_main)):
        done = load_finished(run.run_dir, group, run_key)
        if done is not None:
            caches.reused["groups"] += 1
            results.append(done)
            continue
        trace_dir = run.run_dir / "tb" / "profile" if cfg.report.profile else None
        with profile_trace(trace_dir, worker=group):
            fit = process_group(group, groups[group], train_ds, test_ds, cfg, caches, run.device, run.timer)
        save_group(run.run_dir, fit, run_key)
        results.append(fit.result)
    return results, caches.reused


def _merge(gathered: list[dict]) -> tuple[list, dict, dict, dict]:
    """Every process's results in group order; stage wall and CPU times and reuse counts summed over
    processes."""
    results = sorted((r for part in gathered for r in part["results"]), key=lambda r: r.group)
    reused = {k: sum(part["reused"][k] for part in gathered) for k in gathered[0]["reused"]}
    stage_s, stage_cpu = defaultdict(float), defaultdict(float)
    for part in gathered:  # seconds of work
        for k, v in part["timing"].items():
            stage_s[k] += v
        for k, v in part["cpu"].items():
            stage_cpu[k] += v
    return results, reused, stage_s, stage_cpu


def run_training(cfg: Config, echo: Callable[[str], None] = print, sweep: dict | None = None) -> Path:
    """Fit and evaluate every requested method; returns the run folder.

    ``sweep``: in a sweep, :func:`rgbdpose.cli.compose.sweep_info` (the swept keys, the methods
    of any job), which every run's TensorBoard hparams columns follow.

    Under ``torchrun`` each process fits its share of the groups and rank 0 writes the
    results (see :mod:`rgbdpose.distributed`). A ``threads`` setting is undone when the run
    returns (torch's intra-op threads; the inter-op pool stays as set).
    """
    threads_before = torch.get_num_threads()
    try:
        return _train(cfg, echo, sweep)
    finally:
        torch.set_num_threads(threads_before)


def _train(cfg: Config, echo: Callable[[str], None], sweep: dict | None = None) -> Path:
    t_start, cpu_start = time.perf_counter(), cpu_seconds()
    run = start_run(cfg, echo)
    train_ds, test_ds = open_datasets(cfg, run.root)
    symmetry = load_symmetry(run.root)
    groups = split_groups(train_ds, test_ds, cfg.data.model_level)
    if not groups:
        raise ExperimentError(f"no {cfg.data.model_level} has both training and test images under {run.root}")
    run.echo(
        f"data: {run.root} - {len(train_ds)} training images (videos {list(cfg.data.train_videos)}), "
        f"{len(test_ds)} test images (videos {list(cfg.data.test_videos)}), {len(groups)} {cfg.data.model_level} groups"
    )
    results, reused = _fit_groups(run, groups, train_ds, test_ds)
    gathered = run.ctx.gather({"results": results, "timing": dict(run.timer.seconds),
                               "cpu": dict(run.timer.cpu_seconds), "reused": reused})
    run.ctx.close()  # the last collective: every rank leaves the group now, before rank 0 writes
    if not run.ctx.is_main:
        return run.run_dir
    results, reused, stage_s, stage_cpu = _merge(gathered)
    run.echo(
        f"cache: reused {reused['groups']} finished groups, {reused['features']} feature sets, "
        f"{reused['embeddings']} embeddings and {reused['kernels']} groups' kernels"
    )
    timing = {k: round(v, 3) for k, v in stage_s.items()}
    timing["total"] = round(time.perf_counter() - t_start, 3)
    cpu = {k: round(v, 3) for k, v in stage_cpu.items()}
    cpu["total"] = round(cpu_seconds() - cpu_start, 3)
    metrics = compute_metrics(results, cfg, symmetry, len(train_ds), len(test_ds), timing, cpu,
                              run=machine_info(run.commit, run.device, run.ctx.world_size, run.threads))
    write_results(run.run_dir, results, metrics)
    selection = format_selection(metrics)
    if selection:  # the chosen values beside the settings that produced them, as YAML comments
        comment = "\n".join("# " + line for line in selection.splitlines())
        write_text(run.run_dir / "config.yaml", to_yaml(cfg) + "\n" + comment + "\n")
    write_reports(run.run_dir, results, metrics, cfg, train_ds, test_ds, run.echo, sweep=sweep)
    return run.run_dir
