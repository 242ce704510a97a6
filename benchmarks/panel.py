"""What a panel of renders costs: N renders of the default variant, each rendered and run, as one command.

Issue 30's target: ten renders of the default variant in at most 30 minutes on 2 cores, render
included (180 s a render). This benchmark writes a throwaway protocol with N fresh render seeds
(never the protocol's own: ``--first-seed`` defaults to 9000), runs them through
``rgbdpose.experiment.panel.run_panel`` (submitit's local executor, ``--jobs`` at a time, one thread each), and reports the
panel's wall time per render against the target and, per run, the render's share (from each
run's ``metrics.json``). The reference in the same run is the sum of the runs' own wall times: the
ratio of that sum to the panel's wall time says how far the runs overlapped (not a speed-up over
running them one after the other with two threads each, which this benchmark does not time).

Usage::

    python benchmarks/panel.py [--renders 10] [--jobs 2] [--work runs/bench-panel] [--out benchmarks/results/panel.json]
    python benchmarks/panel.py --quick     # two renders of a tiny set: a smoke run, not a measurement
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rgbdpose.atomic import write_json  # noqa: E402
from rgbdpose.experiment.launcher import LauncherSettings  # noqa: E402
from rgbdpose.experiment.panel import load_protocol, run_panel  # noqa: E402

TARGET_S_PER_RENDER = 30 * 60 / 10
#: ``--quick``: a tiny set and small embeddings (seconds a run).
QUICK_OVERRIDES = ["data.turntable.categories=[coffee_mug]", "data.turntable.instances_per_category=1",
                   "data.turntable.views_per_video=8", "embedding.gb_dim=8", "embedding.dhog_dim=4",
                   "embedding.n_neighbors=5", "regression.learned.steps=10", "report.tensorboard=false"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--renders", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=9000)
    ap.add_argument("--work", default="runs/bench-panel", help="where the runs go (their renders go to data_cache)")
    ap.add_argument("--cache-dir", default=None, help="data.cache_dir of the runs (default: the config's)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "panel.json"))
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    renders = 2 if a.quick else a.renders
    work = Path(a.work)
    proto = load_protocol(ROOT / "configs" / "protocol" / "panel-v1.yaml")
    extra = [*QUICK_OVERRIDES] if a.quick else []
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
                     "total_s": t.get("total")})
    own = sum(r["run_s"] for r in rows)
    result = {"renders": renders, "jobs": a.jobs, "quick": a.quick, "wall_s": round(wall, 1),
              "s_per_render": round(wall / renders, 1), "target_s_per_render": TARGET_S_PER_RENDER,
              "wall_over_target": round(wall / renders / TARGET_S_PER_RENDER, 3),
              "sum_of_runs_s": round(own, 1), "concurrency": round(own / wall, 3) if wall > 0 else None,
              "rows": rows, "machine": platform.processor() or platform.machine(), "python": platform.python_version()}
    print(f"{'seed':>6} {'run s':>8} {'render s':>9}")
    for r in rows:
        print(f"{r['seed']:>6} {r['run_s']:>8.1f} {r['render_s'] if r['render_s'] is not None else '–':>9}")
    print(f"panel: {renders} renders in {wall:.0f} s, {wall / renders:.0f} s a render "
          f"(target {TARGET_S_PER_RENDER:.0f} s: {result['wall_over_target']:.2f}x); "
          f"runs overlapped {result['concurrency']:.2f}x (sum of their wall times / the panel's)")
    write_json(Path(a.out), result)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
