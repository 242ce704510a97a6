"""Multi-category speed-up of ``torchrun --nproc_per_node=P train.py`` over one process.

Runs the same ``train.py`` command twice, once as a plain process and once under
``torchrun --standalone --nproc_per_node=P``, each with its own fresh stage cache (so
neither reuses the other's descriptors or embeddings; the rendered images are shared via
``data.root``), then compares wall time and the ``"methods"`` block of the two
``metrics.json`` files (exactly, and by the largest absolute difference of any number).

Usage::

    python benchmarks/distributed_speedup.py [--categories ball bunny coffee_mug cup]
        [--nproc 2] [--data-root DIR] [--out benchmarks/results/distributed_speedup.json]

Target: >= 1.7x with 2 processes on the 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = 1.7


def loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().strip()
    except OSError:
        return "unknown"


#: ``--quick``: the overrides that make a run on a tiny set take seconds (a smoke test, not a measurement).
QUICK_OVERRIDES = ["embedding.gb_dim=8", "embedding.dhog_dim=4", "embedding.n_neighbors=5", "embedding.solver=eigh",
                   "features.n_keypoints=20", "methods=[dhog,gsgb]", "report.weight_sweep_points=0",
                   "report.projector=false", "progress=false", "threads=1"]


def find_default_root(cache_dir: Path) -> Path | None:
    """The default embedded set in ``cache_dir`` (``TurntableSettings()``), if rendered."""
    sys.path.insert(0, str(ROOT))
    from rgbdpose.data.turntable import TurntableSettings, dataset_dir

    d = dataset_dir(cache_dir, TurntableSettings())
    return d if (d / "symmetry.json").is_file() else None


def max_abs_diff(a, b, path="methods") -> tuple[float, str]:
    """Largest absolute difference between two JSON trees of the same shape (inf if not)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return float("inf"), f"{path}: keys differ"
        worst = (0.0, "")
        for k in a:
            worst = max(worst, max_abs_diff(a[k], b[k], f"{path}.{k}"), key=lambda t: t[0])
        return worst
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return float("inf"), f"{path}: lengths differ"
        worst = (0.0, "")
        for i, (x, y) in enumerate(zip(a, b)):
            worst = max(worst, max_abs_diff(x, y, f"{path}[{i}]"), key=lambda t: t[0])
        return worst
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return abs(float(a) - float(b)), path
    return (0.0, "") if a == b else (float("inf"), f"{path}: {a!r} != {b!r}")


def run(cmd: list[str], log: Path, timeout: float) -> tuple[float, int]:
    t0 = time.perf_counter()
    with open(log, "w") as f:
        try:
            rc = subprocess.run(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            rc = 124
    return time.perf_counter() - t0, rc


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--categories", nargs="+", default=["ball", "bunny", "coffee_mug", "cup"])
    ap.add_argument("--nproc", type=int, default=2)
    ap.add_argument("--cache-dir", type=Path, default=Path("/work/cache"),
                    help="where the default rendered set lives")
    ap.add_argument("--data-root", type=Path, default=None, help="dataset root (default: the rendered set)")
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--timeout", type=float, default=1800)
    ap.add_argument("--work", type=Path, default=None, help="scratch folder (default: a temp dir)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "distributed_speedup.json")
    ap.add_argument("--quick", action="store_true", help="small embeddings and two methods (a smoke test, with "
                    "--data-root a tiny set: seconds; its speed-up means nothing)")
    args = ap.parse_args(argv)
    if args.nproc < 2:
        ap.error(f"--nproc must be >= 2, got {args.nproc}")
    root = args.data_root or find_default_root(args.cache_dir)
    if root is None or not Path(root).is_dir():
        ap.error(f"no rendered set found under {args.cache_dir}; pass --data-root")
    work = args.work or Path(tempfile.mkdtemp(prefix="rgbdpose-dist-"))
    work.mkdir(parents=True, exist_ok=True)
    cats = "[" + ",".join(args.categories) + "]"

    def train_args(tag: str) -> list[str]:
        cache = work / f"cache-{tag}"
        shutil.rmtree(cache, ignore_errors=True)
        return ["train.py", f"data.root={root}", f"data.cache_dir={cache}", f"data.categories={cats}",
                "report.figures=false", "report.tensorboard=false", "device=cpu", f"out={work / ('run-' + tag)}",
                *(QUICK_OVERRIDES if args.quick else [])]

    torchrun = shutil.which("torchrun", path=str(Path(args.python).parent)) or shutil.which("torchrun")
    cmds = {
        "single": [args.python, *train_args("single")],
        "torchrun": [torchrun or "torchrun", "--standalone", f"--nproc_per_node={args.nproc}",
                     *train_args("torchrun")],
    }
    res = {"loadavg_before": loadavg(), "categories": args.categories, "nproc": args.nproc,
           "data_root": str(root), "work": str(work), "cpu_count": os.cpu_count(), "runs": {}}
    for tag, cmd in cmds.items():
        print(f"[{tag}] {' '.join(map(str, cmd))}", flush=True)
        secs, rc = run(cmd, work / f"{tag}.log", args.timeout)
        run_dirs = sorted((work / f"run-{tag}").rglob("metrics.json"))
        res["runs"][tag] = {"cmd": [str(c) for c in cmd], "seconds": secs, "rc": rc,
                            "metrics": str(run_dirs[-1]) if run_dirs else None,
                            "log_tail": (work / f"{tag}.log").read_text()[-3000:]}
        print(f"[{tag}] rc={rc} {secs:.1f} s  loadavg {loadavg()}", flush=True)
        if rc != 0:
            print(res["runs"][tag]["log_tail"])
    res["loadavg_after"] = loadavg()
    s, t = res["runs"]["single"], res["runs"]["torchrun"]
    if s["rc"] == 0 and t["rc"] == 0 and s["metrics"] and t["metrics"]:
        ms = json.loads(Path(s["metrics"]).read_text())
        mt = json.loads(Path(t["metrics"]).read_text())
        res["speedup"] = s["seconds"] / t["seconds"]
        res["speedup_pass"] = bool(res["speedup"] >= TARGET)
        res["methods_identical"] = ms.get("methods") == mt.get("methods")
        res["methods_max_abs_diff"], res["methods_max_diff_at"] = max_abs_diff(ms.get("methods"), mt.get("methods"))
        res["timing_single"] = ms.get("timing_s")
        res["timing_torchrun"] = mt.get("timing_s")
        print(f"speed-up {res['speedup']:.2f}x with {args.nproc} processes (target >= {TARGET}: "
              f"{'PASS' if res['speedup_pass'] else 'FAIL'}); metrics 'methods' identical: "
              f"{res['methods_identical']} (max |diff| {res['methods_max_abs_diff']:.3g} at {res['methods_max_diff_at']})")
    else:
        res["speedup"] = None
        print("a run failed; see the log tails above (and in the JSON)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=args.out.parent, prefix=args.out.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(res, f, indent=2)
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main()
