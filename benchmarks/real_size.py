"""The real-size Table 1, measured end to end: 51 groups of about 600 training and 300 test images.

The RGB-D Object dataset has 51 categories; after its every-5th-frame subsampling a category has
about 600 training images (videos 1 and 4) and 300 test images (video 2). This benchmark renders
a turntable set of that shape from the embedded renderer: ``--groups`` groups taken in order from
the renderer's 11 shapes under seeds 0, 1, ... (a new seed draws new instances, poses and
cameras), each group 6 instances x 50 views per video (600 / 300 images). Then it runs the whole
table, ``train.py`` with the default methods, once per seed's set, under ``torchrun`` with
``--processes`` ranks (as ``scripts/run.sh`` does), for each of ``--paths``:

* ``exact``: exact neighbour search, exact set kernel, double-precision eigensolver (the default
  pipeline until 2026-12-24);
* ``scalable``: ``configs/ablation/scalable.yaml``'s paths (faiss HNSW neighbours, ``rff`` set
  kernel with 1024 frequencies; needs ``pip install 'rgbdpose[fast]'``).

Every run starts from an empty stage cache of its own (the rendered images are shared), so each
path pays for its descriptors, embeddings, kernels and fits. Measured: the render's wall time,
every run's wall time, its stage clocks (``metrics.json``'s ``timing_s``: seconds summed over the
ranks), and the peak resident memory of the whole process tree (sampled from ``/proc`` every
0.2 s). The table: each method's mean, median and standard deviation of the per-group mean
accuracy over all groups.

Usage::

    python benchmarks/real_size.py [--groups 51] [--paths exact scalable] [--processes 2]
        [--cache-dir data_cache] [--work DIR] [--out benchmarks/results/real_size.json]

``--quick`` (a smoke test, not a measurement): 2 groups of 1 instance x 10 views, tiny embeddings.
Writes the JSON atomically after every run, so a stopped benchmark keeps what it finished.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rgbdpose.atomic import write_json  # noqa: E402
from rgbdpose.data.turntable import TurntableSettings, ensure_turntable  # noqa: E402

#: The RGB-D Object dataset's categories, and the protocol's size of one (docs/data.md).
REAL_GROUPS, INSTANCES, VIEWS = 51, 6, 50
#: Each path's overrides, spelled out: the default changed on 2026-12-24 (rff set kernel, single
#: precision eigensolver), and these paths are the ones every earlier measurement ran.
PATHS = {"exact": ["kernels.set_kernel=exact", "embedding.solver_precision=double"],
         "scalable": ["embedding.knn=approx", "kernels.set_kernel=rff", "kernels.rff_frequencies=1024",
                      "embedding.solver_precision=double"]}
#: The stages of ``timing_s`` reported per path (seconds summed over ranks).
STAGES = ("features", "graph", "knn", "eigensolver", "embedding", "kernels", "folds", "fit", "predict")
QUICK_OVERRIDES = ["embedding.gb_dim=8", "embedding.dhog_dim=4", "embedding.n_neighbors=5", "embedding.solver=eigh",
                   "features.n_keypoints=20", "methods=[dhog,gsgb,mkl-f]", "report.figures=false",
                   "report.tensorboard=false"]


def group_plan(groups: int, shapes: tuple[str, ...]) -> list[tuple[int, tuple[str, ...]]]:
    """``(seed, categories)`` per rendered set: the shapes in order under seed 0, 1, ... until
    ``groups`` groups are planned."""
    plan, left, seed = [], groups, 0
    while left > 0:
        take = shapes[: min(left, len(shapes))]
        plan.append((seed, take))
        left -= len(take)
        seed += 1
    return plan


class PeakRSS:
    """Peak resident memory (bytes) of a process and all its descendants, sampled from /proc."""

    def __init__(self, pid: int, every: float = 0.2) -> None:
        self.pid, self.every, self.peak = pid, every, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _tree(self) -> list[int]:
        children: dict[int, list[int]] = {}
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                try:
                    ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
                except (OSError, IndexError, ValueError):
                    continue
                children.setdefault(ppid, []).append(int(d.name))
        out, todo = [], [self.pid]
        while todo:
            p = todo.pop()
            out.append(p)
            todo.extend(children.get(p, []))
        return out

    def _rss(self) -> int:
        total = 0
        for p in self._tree():
            try:
                for line in Path(f"/proc/{p}/status").read_text().splitlines():
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) * 1024
            except OSError:
                pass
        return total

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self._rss())
            self._stop.wait(self.every)

    def __enter__(self) -> "PeakRSS":
        if Path("/proc/self/status").is_file():
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()


def train_command(python: str, processes: int, overrides: list[str]) -> list[str]:
    if processes <= 1:
        return [python, str(ROOT / "train.py"), *overrides]
    return [python, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={processes}",
            str(ROOT / "train.py"), *overrides]


def run_training(cmd: list[str], log: Path, timeout: float, env: dict) -> dict:
    t0 = time.perf_counter()
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, env=env)
        with PeakRSS(proc.pid) as mem:
            try:
                rc = proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                rc = -9
    return {"wall_s": time.perf_counter() - t0, "returncode": rc, "peak_rss_gb": mem.peak / 2**30}


def summarise(metrics: list[dict]) -> dict:
    """Each method's mean, median and std over groups of the per-group mean accuracy, and the
    stage clocks summed over runs."""
    per_method: dict[str, list[float]] = {}
    for m in metrics:
        for name, res in m["methods"].items():
            per_method.setdefault(name, []).extend(float(c["mean"]) for c in res["per_category"].values())
    table = {name: {"groups": len(acc), "mean": statistics.fmean(acc), "median": statistics.median(acc),
                    "std": statistics.stdev(acc) if len(acc) > 1 else 0.0}
             for name, acc in per_method.items()}
    stages = {s: sum(float(m.get("timing_s", {}).get(s, 0.0)) for m in metrics) for s in STAGES}
    return {"table": table, "stage_s_summed_over_ranks": stages}


def print_report(result: dict) -> None:
    print(f"\nrender: {result['render']['groups']} groups, {result['render']['wall_s']:.1f} s "
          f"({result['render']['workers']} workers)")
    for path, r in result["paths"].items():
        s = r.get("summary")
        if not s:
            continue
        print(f"\n[{path}] {r['groups']} groups in {len(r['runs'])} runs: {r['wall_s']:.1f} s wall "
              f"({r['wall_s'] / 60:.1f} min), peak RSS {max(x['peak_rss_gb'] for x in r['runs']):.2f} GB")
        print("  stage clocks (s, summed over ranks): " +
              ", ".join(f"{k} {v:.0f}" for k, v in s["stage_s_summed_over_ranks"].items()))
        print(f"  {'method':<14}{'groups':>7}{'mean':>8}{'median':>8}{'std':>7}")
        for name, t in s["table"].items():
            print(f"  {name:<14}{t['groups']:>7}{t['mean']:>8.2f}{t['median']:>8.2f}{t['std']:>7.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--groups", type=int, default=REAL_GROUPS)
    ap.add_argument("--paths", nargs="+", default=list(PATHS), choices=list(PATHS))
    ap.add_argument("--processes", type=int, default=2, help="torchrun ranks per run (1: a plain process)")
    ap.add_argument("--cache-dir", type=Path, default=ROOT / "data_cache", help="where the rendered sets go")
    ap.add_argument("--work", type=Path, default=None, help="run folders and their stage caches (default: a temp dir)")
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--timeout", type=float, default=6 * 3600, help="seconds per training run")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "real_size.json")
    ap.add_argument("--quick", action="store_true", help="2 groups of 1 instance x 10 views (a smoke test)")
    a = ap.parse_args(argv)
    if a.groups < 1:
        ap.error(f"--groups must be >= 1, got {a.groups}")
    if a.processes < 1:
        ap.error(f"--processes must be >= 1, got {a.processes}")
    instances, views, groups = (1, 10, min(a.groups, 2)) if a.quick else (INSTANCES, VIEWS, a.groups)
    work = a.work or Path(tempfile.mkdtemp(prefix="real_size_"))
    work.mkdir(parents=True, exist_ok=True)
    shapes = TurntableSettings().categories
    plan = group_plan(groups, shapes)
    result = {"groups": groups, "instances_per_category": instances, "views_per_video": views,
              "plan": [{"seed": s, "categories": list(c)} for s, c in plan], "processes": a.processes,
              "machine": {"node": platform.node(), "cpus": os.cpu_count(), "python": platform.python_version(),
                          "date": time.strftime("%Y-%m-%d"), "loadavg_start": os.getloadavg()[0]},
              "render": {}, "paths": {}}

    # 1. the render, once for every path
    roots, t0 = [], time.perf_counter()
    for seed, cats in plan:
        st = TurntableSettings(categories=cats, instances_per_category=instances, views_per_video=views, seed=seed)
        roots.append(ensure_turntable(a.cache_dir, st, workers=max(1, a.processes), progress=False))
        print(f"rendered seed {seed}: {len(cats)} groups -> {roots[-1]}", flush=True)
    result["render"] = {"wall_s": time.perf_counter() - t0, "groups": groups, "workers": max(1, a.processes),
                        "note": "0 s when every set was already in --cache-dir"}
    write_json(a.out, result)

    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    if a.processes > 1:
        env["OMP_NUM_THREADS"] = "1"
    import torch

    result["machine"]["torch"] = torch.__version__
    # 2. the table, per path, from an empty stage cache each
    for path in a.paths:
        runs, metrics = [], []
        start = time.perf_counter()
        for (seed, cats), root in zip(plan, roots):
            run_dir = work / path / f"seed{seed}"
            shutil.rmtree(run_dir, ignore_errors=True)
            run_dir.mkdir(parents=True)
            overrides = [f"data.root={root}", f"data.cache_dir={run_dir / 'cache'}", f"out={run_dir / 'run'}",
                         "progress=false", *PATHS[path], *(QUICK_OVERRIDES if a.quick else [])]
            if a.processes <= 1:
                overrides.append("threads=1")
            r = run_training(train_command(a.python, a.processes, overrides), run_dir / "train.log",
                             a.timeout, env)
            r.update(seed=seed, groups=len(cats))
            if r["returncode"] != 0:
                raise SystemExit(f"real_size: the {path} run of seed {seed} failed (exit {r['returncode']}); "
                                 f"see {run_dir / 'train.log'}")
            m = json.loads((run_dir / "run" / "metrics.json").read_text())
            r["timing_s"] = m.get("timing_s", {})
            runs.append(r)
            metrics.append(m)
            result["paths"][path] = {"groups": sum(x["groups"] for x in runs), "runs": runs,
                                     "wall_s": time.perf_counter() - start, "summary": summarise(metrics)}
            write_json(a.out, result)
            print(f"[{path}] seed {seed}: {len(cats)} groups in {r['wall_s']:.1f} s, peak RSS "
                  f"{r['peak_rss_gb']:.2f} GB", flush=True)
    print_report(result)
    write_json(a.out, result)
    print(f"\nwrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
