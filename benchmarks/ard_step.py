"""What one training step of the learned kernels costs: the ARD visual+depth kernels and the end-to-end depth branch.

One step is the forward and backward pass of the held-out objective over the cross-elevation
folds (two folds, each training on one half of the images and scoring the other half):

* ``ard``: :func:`rgbdpose.regression.weighting.ard.ard_objective`, gradients in η, log λ and one
  log-bandwidth per visual (``--rgb-dim``) and depth (``--depth-dim``) embedding dimension;
  the visual kernels are exact ARD set kernels on ``--features`` features per image;
* ``depth-e2e``: :func:`rgbdpose.regression.weighting.depth_branch.depth_branch_objective`, gradients in
  the graph and kernel log-scales and log λ, from ``--dhog-dim`` descriptors (float64) through
  the dense affinity, the eigenmap (``subspace_eigh``), the out-of-sample map, G and the solve.

Time is the median of ``--repeats`` steps after a warm-up step. Peak memory is
``torch.cuda.max_memory_allocated`` growth on CUDA; on the CPU (tracemalloc does not see torch's
allocations) the peak RSS growth of one step in a fresh process.

Usage::

    python benchmarks/ard_step.py                 # protocol size: 600 images x 45 features, d = 100 / 75
    python benchmarks/ard_step.py --quick         # tiny, a few seconds (CI; --smoke is the same)
    python benchmarks/ard_step.py --device cuda
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rgbdpose.atomic import write_json  # noqa: E402
from rgbdpose.kernels import median_heuristic  # noqa: E402
from rgbdpose.regression.weighting.ard import Coordinates, FoldCoordinates, ard_objective  # noqa: E402
from rgbdpose.regression.circular import angles_to_targets  # noqa: E402
from rgbdpose.regression.weighting.depth_branch import DepthBranchSettings, DepthFold, depth_branch_objective  # noqa: E402

BRANCHES = ("ard", "depth-e2e")
DTYPES = {"float32": torch.float32, "float64": torch.float64}
PROTOCOL = {"images": 600, "features": 45, "rgb_dim": 100, "depth_dim": 75, "dhog_dim": 729}
SMOKE = {"images": 40, "features": 10, "rgb_dim": 16, "depth_dim": 12, "dhog_dim": 64}


def _halves(n: int, device) -> tuple:
    return torch.arange(0, n, 2, device=device), torch.arange(1, n, 2, device=device)


def ard_inputs(size: dict, dtype, device, seed: int = 0):
    """Random embedded coordinates (about 10 % padded features) in the two folds' shape."""
    g = torch.Generator().manual_seed(seed)
    n, k = size["images"], size["features"]
    y = torch.randn(n, k, size["rgb_dim"], generator=g, dtype=dtype)
    v = torch.rand(n, k, generator=g) > 0.1
    v[:, 0] = True
    z = torch.randn(n, size["depth_dim"], generator=g, dtype=dtype)
    theta = torch.rand(n, generator=g, dtype=torch.float64) * 360
    y, v, z = y.to(device), v.to(device), z.to(device)
    ev, od = _halves(n, device)

    def part(i, training):
        if not training:
            return Coordinates(y[i], v[i], z[i])
        return Coordinates(y[i], v[i], z[i], float(median_heuristic(y[i], v[i])), float(median_heuristic(z[i])))

    folds = [FoldCoordinates(ev, od, part(ev, True), part(od, False)),
             FoldCoordinates(od, ev, part(od, True), part(ev, False))]
    return folds, angles_to_targets(theta).to(device)


def depth_inputs(size: dict, device, seed: int = 0):
    """Random non-negative descriptors (dHOG-like), float64, in the two folds' shape."""
    g = torch.Generator().manual_seed(seed)
    n = size["images"]
    x = torch.rand(n, size["dhog_dim"], generator=g, dtype=torch.float64).to(device)
    theta = torch.rand(n, generator=g, dtype=torch.float64) * 360
    ev, od = _halves(n, device)
    return [DepthFold(ev, od, x[ev], x[od]), DepthFold(od, ev, x[od], x[ev])], angles_to_targets(theta).to(device)


def step(branch: str, inputs, size: dict) -> float:
    """One forward + backward; returns the loss."""
    folds, V = inputs
    dev = V.device
    f64 = torch.float64
    if branch == "ard":
        logits = torch.zeros(2, dtype=f64, device=dev, requires_grad=True)
        la = torch.tensor(math.log(1e-2), dtype=f64, device=dev, requires_grad=True)
        u = torch.zeros(size["rgb_dim"], dtype=f64, device=dev, requires_grad=True)
        w = torch.zeros(size["depth_dim"], dtype=f64, device=dev, requires_grad=True)
        loss, _ = ard_objective(folds, V, torch.softmax(logits, 0), la.exp(), u, w)
    else:
        a = torch.zeros((), dtype=f64, device=dev, requires_grad=True)
        b = torch.zeros((), dtype=f64, device=dev, requires_grad=True)
        la = torch.tensor(math.log(1e-2), dtype=f64, device=dev, requires_grad=True)
        s = DepthBranchSettings(n_components=size["depth_dim"])
        loss, _ = depth_branch_objective(folds, V, a.exp(), b.exp(), la.exp(), settings=s)
    loss.backward()
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)
    return float(loss.detach())


def build(branch, size, dtype, device):
    return ard_inputs(size, dtype, device) if branch == "ard" else depth_inputs(size, device)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def peak_memory_mb(branch, size, dtype_name, device) -> float | None:
    """Peak memory growth (MB) of one step: the CUDA allocator's, or a fresh CPU process's RSS."""
    if device.startswith("cuda"):
        inputs = build(branch, size, DTYPES[dtype_name], device)
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
        step(branch, inputs, size)
        return (torch.cuda.max_memory_allocated() - base) / 2**20
    if not Path("/proc/self/statm").exists():
        return None
    cmd = [sys.executable, str(Path(__file__).resolve()), "--memory-child", branch, "--size-json", json.dumps(size),
           "--dtype", dtype_name]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"memory child {branch} failed:\n{proc.stderr[-2000:]}")
    return float(proc.stdout.strip().splitlines()[-1])


def _memory_child(branch, size, dtype) -> None:
    warm = SMOKE | {"images": 8, "depth_dim": 3}
    step(branch, build(branch, warm, dtype, "cpu"), warm)  # warm-up: lazy initialisation is not the step's memory
    inputs = build(branch, size, dtype, "cpu")
    base = _rss_mb()
    step(branch, inputs, size)
    print(max(0.0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - base))  # KiB on Linux


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for key, val in PROTOCOL.items():
        ap.add_argument(f"--{key.replace('_', '-')}", type=int, default=None, help=f"default {val} ({SMOKE[key]} with --quick)")
    ap.add_argument("--quick", "--smoke", dest="smoke", action="store_true", help="tiny sizes, one repeat: a few seconds")
    ap.add_argument("--branches", default=",".join(BRANCHES), help="comma-separated subset of " + ", ".join(BRANCHES))
    ap.add_argument("--dtype", choices=sorted(DTYPES), default="float32", help="the visual coordinates' dtype (depth: float64)")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-memory", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "ard_step.json")
    ap.add_argument("--memory-child", choices=BRANCHES, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--size-json", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    dtype = DTYPES[args.dtype]
    if args.memory_child is not None:
        return _memory_child(args.memory_child, json.loads(args.size_json), dtype)
    base = SMOKE if args.smoke else PROTOCOL
    size = {k: (getattr(args, k) if getattr(args, k) is not None else v) for k, v in base.items()}
    repeats = 1 if args.smoke else args.repeats
    branches = [b for b in args.branches.split(",") if b]
    bad = [b for b in branches if b not in BRANCHES]
    if bad:
        ap.error(f"unknown branches {bad}; choose from {BRANCHES}")

    rows = []
    for branch in branches:
        inputs = build(branch, size, dtype, args.device)
        step(branch, inputs, size)  # warm-up: first-call costs
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            step(branch, inputs, size)
            walls.append(time.perf_counter() - t0)
        rows.append({"branch": branch, **size, "folds": 2, "step_s": statistics.median(walls), "steps_timed": repeats,
                     "peak_mb": None if args.no_memory else peak_memory_mb(branch, size, args.dtype, args.device)})
    print(f"one training step (forward + backward, 2 cross-elevation folds of n/2 train / n/2 held-out); "
          f"visual {args.dtype}, depth float64, on {args.device}, {torch.get_num_threads()} threads, "
          f"median of {repeats}")
    print(f"{'branch':<11}{'n':>5}{'K':>4}{'d_rgb':>6}{'d_depth':>8}{'D_dhog':>7}{'step s':>9}{'peak ΔMB':>10}")
    for r in rows:
        peak = f"{r['peak_mb']:.0f}" if r["peak_mb"] is not None else "-"
        print(f"{r['branch']:<11}{r['images']:>5}{r['features']:>4}{r['rgb_dim']:>6}{r['depth_dim']:>8}"
              f"{r['dhog_dim']:>7}{r['step_s']:>9.3f}{peak:>10}")
    result = {"meta": {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "torch": torch.__version__,
                       "dtype": args.dtype, "device": args.device, "threads": torch.get_num_threads(),
                       "machine": platform.processor() or platform.machine(), "repeats": repeats,
                       "peak_memory": "torch.cuda.max_memory_allocated growth" if args.device.startswith("cuda")
                       else "peak RSS growth of one step in a fresh process"},
              "rows": rows}
    write_json(args.out, result)
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
