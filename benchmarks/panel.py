"""What a panel of renders costs: N renders of the default variant, each rendered and run, as one command.

Issue 36's target: ten renders of the default variant in at most 15 minutes on 2 cores, render
included (90 s a render; issue 30's was 180 s). This benchmark writes a throwaway protocol with N fresh render seeds
(never the protocol's own: ``--first-seed`` defaults to 9000), runs them through
``rgbdpose.experiment.panel.run_panel`` (submitit's local executor, ``--jobs`` at a time, one thread each), and reports the
panel's wall time per render against the target and, per run, the render's share (from each
run's ``metrics.json``). The reference in the same run is the sum of the runs' own wall times: the
ratio of that sum to the panel's wall time says how far the runs overlapped (not a speed-up over
running them one after the other with two threads each, which this benchmark does not time).
It also prints each stage's median over the runs, wall and CPU seconds (``metrics.json``'s
``timing_s`` and ``timing_cpu_s``; a run without CPU times, from before 2026-12-24, shows "–").

Usage::

    python benchmarks/panel.py [--renders 10] [--jobs 2] [--work runs/bench-panel] [--out benchmarks/results/panel.json]
    python benchmarks/panel.py --quick     # two renders of a tiny set: a smoke run, not a measurement
    python benchmarks/panel.py --renders 2 --set data.turntable.supersample=1 --set embedding.knn=approx
                                           # what a candidate configuration costs (train.py overrides)
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rgbdpose.atomic import write_json  # noqa: E402
from rgbdpose.experiment.launcher import LauncherSettings  # noqa: E402
from rgbdpose.experiment.panel import load_protocol, run_panel  # noqa: E402

TARGET_S_PER_RENDER = 15 * 60 / 10
#: ``--quick``: a tiny set and small embeddings (seconds a run).
QUICK_OVERRIDES = ["data.turntable.categories=[coffee_mug]", "data.turntable.instances_per_category=1",
                   "data.turntable.views_per_video=8", "embedding.gb_dim=8", "embedding.dhog_dim=4",
                   "embedding.n_neighbors=5", "regression.learned.steps=10", "report.tensorboard=false"]


def stage_medians(rows: list[dict]) -> dict:
    """``{stage: {"wall_s", "cpu_s"}}``: each stage's median over the runs (None where no run has it)."""
    names = list(dict.fromkeys(k for r in rows for k in r["timing_s"]))
    out = {}
    for k in names:
        wall = [r["timing_s"][k] for r in rows if k in r["timing_s"]]
        cpu = [r["timing_cpu_s"][k] for r in rows if k in r.get("timing_cpu_s", {})]
        out[k] = {"wall_s": round(statistics.median(wall), 2), "cpu_s": round(statistics.median(cpu), 2) if cpu else None}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--renders", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=9000)
    ap.add_argument("--work", default="runs/bench-panel", help="where the runs go (their renders go to data_cache)")
    ap.add_argument("--cache-dir", default=None, help="data.cache_dir of the runs (default: the config's)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "panel.json"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a train.py override for every run (repeatable): time a candidate configuration")
    a = ap.parse_args(argv)
    renders = 2 if a.quick else a.renders
    work = Path(a.work)
    proto = load_protocol(ROOT / "configs" / "protocol" / "panel-v1.yaml")
    bad = [o for o in a.set if "=" not in o]
    if bad:
        ap.error(f"--set expects KEY=VALUE, got {bad[0]!r}")
    extra = [*QUICK_OVERRIDES] if a.quick else []
    extra += a.set
    if a.cache_dir:
        extra.append(f"data.cache_dir={a.cache_dir}")
    seeds = list(range(a.first_seed, a.first_seed + renders))
    proto["overrides"] = [*proto["overrides"], *extra]
    proto["variants"] = {"default": {"overrides": [], "development": [], "confirmation": seeds}}
    t0 = time.perf_counter()
    done = run_panel(proto, "confirmation", work, launcher=LauncherSettings(jobs=a.jobs))
    wall = time.perf_counter() - t0
    rows = []
    for d in done:
        m = json.loads((work / "default" / f"seed-{d['seed']}" / "metrics.json").read_text())
        t = m.get("timing_s", {})
        rows.append({"seed": d["seed"], "run_s": round(d["seconds"], 1), "render_s": t.get("render"),
                     "total_s": t.get("total"), "timing_s": t, "timing_cpu_s": m.get("timing_cpu_s", {})})
    own = sum(r["run_s"] for r in rows)
    result = {"renders": renders, "jobs": a.jobs, "quick": a.quick, "overrides": a.set, "wall_s": round(wall, 1),
              "s_per_render": round(wall / renders, 1), "target_s_per_render": TARGET_S_PER_RENDER,
              "wall_over_target": round(wall / renders / TARGET_S_PER_RENDER, 3),
              "sum_of_runs_s": round(own, 1), "concurrency": round(own / wall, 3) if wall > 0 else None,
              "stages": stage_medians(rows), "rows": rows,
              "machine": platform.processor() or platform.machine(), "python": platform.python_version()}
    print(f"{'seed':>6} {'run s':>8} {'render s':>9}")
    for r in rows:
        print(f"{r['seed']:>6} {r['run_s']:>8.1f} {r['render_s'] if r['render_s'] is not None else '–':>9}")
    print(f"panel: {renders} renders in {wall:.0f} s, {wall / renders:.0f} s a render "
          f"(target {TARGET_S_PER_RENDER:.0f} s: {result['wall_over_target']:.2f}x); "
          f"runs overlapped {result['concurrency']:.2f}x (sum of their wall times / the panel's)")
    print(f"\n{'stage':<18} {'wall s':>8} {'CPU s':>8}   (median over the runs)")
    for name, st in result["stages"].items():
        cpu = "–" if st["cpu_s"] is None else f"{st['cpu_s']:.1f}"
        print(f"{name:<18} {st['wall_s']:>8.1f} {cpu:>8}")
    write_json(Path(a.out), result)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
