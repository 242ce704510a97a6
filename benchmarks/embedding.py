"""Benchmark: local-feature graph + Laplacian eigenmaps + out-of-sample, time and peak memory.

Each configuration runs in a fresh child process, so its peak resident memory (``ru_maxrss``
from ``os.wait4``) is its own; the torch import baseline is measured the same way and
reported beside it. On CUDA, ``torch.cuda.max_memory_allocated`` is reported instead.

Synthetic category: ``n_img = N / 45`` images x 45 keypoints x F = 204, features a smooth
function of a pose angle plus noise (a 1-D manifold, like a turntable sequence), L2-normalised
like GB descriptors.

Usage::

    python benchmarks/embedding.py                  # N = 1k, 4k, 16k, 32k and the 27k target
    python benchmarks/embedding.py --sizes 1000 4000 --n-components 100

Writes ``benchmarks/results/embedding.json`` (atomically) and ``benchmarks/results/embedding.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
K = 45
F_DIM = 204


def synthetic_category(n_img, k=K, f_dim=F_DIM, noise=0.05, seed=0):
    import torch

    g = torch.Generator().manual_seed(seed)
    theta = torch.rand(n_img, generator=g, dtype=torch.float64) * 360
    t = torch.deg2rad(theta)
    basis = torch.stack([torch.cos(t), torch.sin(t), torch.cos(2 * t), torch.sin(2 * t)], 1)
    w = torch.randn(k, 4, f_dim, generator=g, dtype=torch.float64)
    b = torch.randn(k, f_dim, generator=g, dtype=torch.float64)
    f = b[None] + 0.7 * torch.einsum("nc,kcf->nkf", basis, w)
    f = f + noise * math.sqrt(f_dim) / 4 * torch.randn(n_img, k, f_dim, generator=g, dtype=torch.float64)
    f = f / f.norm(dim=-1, keepdim=True)
    loc0 = torch.rand(k, 2, generator=g, dtype=torch.float64)
    loc = (loc0[None] + 0.05 * torch.stack([torch.cos(t), torch.sin(t)], 1)[:, None, :]).clamp(0, 1)
    valid = torch.ones(n_img, k, dtype=torch.bool)
    return f, loc, valid, theta


def child(args) -> dict:
    """One configuration, run inside the child process; returns the measurements."""
    import torch

    sys.path.insert(0, str(ROOT))
    from rgbdpose.embedding import embed_out_of_sample, laplacian_eigenmaps, local_feature_graph

    dev = torch.device(args.device)
    if args.solver == "none":  # baseline: import + data only
        synthetic_category(max(1, args.n // K))
        return {}
    n_img = max(2, args.n // K)
    f, loc, valid, theta = synthetic_category(n_img + args.n_test)
    f, loc, valid, theta = (x.to(dev) for x in (f, loc, valid, theta))
    ftr, ltr, vtr, ttr = f[:n_img], loc[:n_img], valid[:n_img], theta[:n_img]
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    a, sf = local_feature_graph(ftr, ltr, vtr, ttr, sigma_x=0.1, sigma_f="median", n_neighbors=10,
                                sigma_theta=30.0, return_sigma_f=True)
    if dev.type == "cuda":
        torch.cuda.synchronize()
    t1 = time.perf_counter()
    y = laplacian_eigenmaps(a, args.n_components, solver=args.solver, check_connected=True)
    if dev.type == "cuda":
        torch.cuda.synchronize()
    t2 = time.perf_counter()
    out = embed_out_of_sample(ftr[vtr], y, f[n_img:], loc[n_img:], valid[n_img:], sigma_x=0.1, sigma_f=sf,
                              n_neighbors=10)
    if dev.type == "cuda":
        torch.cuda.synchronize()
    t3 = time.perf_counter()
    assert torch.isfinite(out).all()
    res = {
        "nodes": int(vtr.sum()), "images": n_img, "nnz": int(a._nnz()),
        "graph_s": t1 - t0, "solve_s": t2 - t1, "total_s": t2 - t0,
        "oos_ms_per_image": 1000 * (t3 - t2) / args.n_test,
    }
    if dev.type == "cuda":
        res["cuda_peak_mb"] = torch.cuda.max_memory_allocated() / 2**20
    return res


def run_child(n, solver, n_components, device, n_test, timeout):
    cmd = [sys.executable, __file__, "--child", "--n", str(n), "--solver", solver, "--n-components",
           str(n_components), "--device", device, "--n-test", str(n_test)]
    with tempfile.TemporaryFile() as out:
        p = subprocess.Popen(cmd, stdout=out, stderr=subprocess.PIPE, env={**os.environ, "PYTHONWARNINGS": "ignore"})
        t0 = time.time()
        while True:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.time() - t0 > timeout:
                p.kill()
                pid, status, ru = os.wait4(p.pid, 0)
                return {"error": f"timeout after {timeout} s"}
            time.sleep(0.05)
        out.seek(0)
        text = out.read().decode()
    if os.waitstatus_to_exitcode(status) != 0:
        return {"error": p.stderr.read().decode()[-500:]}
    res = json.loads(text.strip().splitlines()[-1])
    res["peak_rss_mb"] = ru.ru_maxrss / 1024  # Linux: KiB
    return res


def atomic_write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(obj, fh, indent=2)
    os.replace(tmp, path)


def plot(rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for solver, marker in (("eigh", "o"), ("eigsh", "s"), ("lobpcg", "^")):
        pts = sorted((r["nodes"], r["total_s"]) for r in rows if r.get("solver") == solver and "total_s" in r)
        if pts:
            ax.loglog(*zip(*pts), marker=marker, label=f"graph + {solver}")
        gpts = sorted((r["nodes"], r["graph_s"]) for r in rows if r.get("solver") == solver and "graph_s" in r)
        if gpts and solver == "eigsh":
            ax.loglog(*zip(*gpts), ls="--", color="gray", label="graph build only")
    ax.axhline(120, color="r", lw=0.8, ls=":", label="target 2 min")
    ax.axvline(27000, color="k", lw=0.8, ls=":", label="27k nodes")
    ax.set_xlabel("nodes N (45 keypoints x images)")
    ax.set_ylabel("time (s)")
    ax.set_title("Local-feature graph + Laplacian eigenmaps")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000, 16000, 27000, 32000])
    ap.add_argument("--dense-max", type=int, default=4000, help="largest N for the dense eigh run")
    ap.add_argument("--n-components", type=int, default=100)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--n-test", type=int, default=20, help="test images for the out-of-sample timing")
    ap.add_argument("--timeout", type=float, default=900)
    ap.add_argument("--out", type=Path, default=RESULTS / "embedding.json")
    ap.add_argument("--quick", action="store_true", help="one small graph (a smoke test: seconds)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--solver", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args)))
        return
    import torch

    if args.quick:  # one child process: the iterative solver on one small graph, no baseline
        args.sizes, args.dense_max, args.n_components, args.n_test = [300], 0, 8, 2

    iterative = "lobpcg" if args.device.startswith("cuda") else "eigsh"
    base = {} if args.quick else run_child(1000, "none", args.n_components, args.device, args.n_test, args.timeout)
    base_mb = base.get("peak_rss_mb", float("nan"))
    rows = []
    print(f"torch {torch.__version__}, device {args.device}, threads {torch.get_num_threads()}, d = {args.n_components}")
    print(f"baseline peak RSS (python + torch + data): {base_mb:.0f} MB")
    hdr = f"{'N':>7} {'images':>6} {'solver':>7} {'nnz':>9} {'graph s':>8} {'solve s':>8} {'total s':>8} {'peak MB':>8} {'oos ms/img':>10}"
    print(hdr)
    for n in args.sizes:
        for solver in (["eigh"] if n <= args.dense_max else []) + [iterative]:
            r = run_child(n, solver, args.n_components, args.device, args.n_test, args.timeout)
            r.update(n_requested=n, solver=solver)
            rows.append(r)
            if "error" in r:
                print(f"{n:>7} {'':>6} {solver:>7}  ERROR {r['error'][-200:]}")
                continue
            mem = r.get("cuda_peak_mb", r["peak_rss_mb"])
            print(f"{r['nodes']:>7} {r['images']:>6} {solver:>7} {r['nnz']:>9} {r['graph_s']:>8.2f} {r['solve_s']:>8.2f} "
                  f"{r['total_s']:>8.2f} {mem:>8.0f} {r['oos_ms_per_image']:>10.2f}")
    meta = {"torch": torch.__version__, "device": args.device, "threads": torch.get_num_threads(),
            "cpu_count": os.cpu_count(), "n_components": args.n_components, "keypoints": K, "feature_dim": F_DIM,
            "baseline_peak_rss_mb": base_mb, "target": {"nodes": 27000, "seconds": 120, "memory_gb": 4}}
    atomic_write_json(args.out, {"meta": meta, "rows": rows})
    plot(rows, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
