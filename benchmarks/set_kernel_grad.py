"""What the exact set-kernel gradient costs: ``exact_set_kernel`` against plain autograd through ``set_kernel``.

For the training kernel ``K(Y, Y)`` of random sets (A images x K features x d dims, about 20 %
padding) and the loss ``sum(W * K)`` with a fixed random ``W``, each method is timed for

* ``fwd``: the forward pass with a learnable sigma (the exact function also accumulates ``S``);
* ``fwd+bwd sigma``: forward and backward, gradient w.r.t. sigma only (learning the bandwidth);
* ``fwd+bwd y+sigma``: gradient w.r.t. the features too (recomputes the pair terms in chunks),

with the median of ``--repeats`` runs. Memory is what autograd keeps for backward beyond the
inputs (counted with ``torch.autograd.graph.saved_tensors_hooks``), and the peak during
``fwd+bwd y+sigma``: ``torch.cuda.max_memory_allocated`` on CUDA; on the CPU (where tracemalloc
does not see torch's allocations) the peak RSS growth of one call in a fresh process.

``--forward-sizes`` (default the protocol's n = 300, K = 45, d = 100) are run for the exact
function's forward only (with a learnable sigma, so ``S`` is accumulated), once, to keep the
default run near a minute on one thread. The sigma backward then costs one ``(A, B)`` product
and the feature backward about two more forwards (see the ratio at the sizes above). There
plain autograd would keep several ``(chunk, K, B, K2)`` blocks: its saved bytes are
extrapolated from the largest size of ``--sizes`` instead of allocated.

Usage::

    python benchmarks/set_kernel_grad.py [--quick] [--sizes 40x20x16,100x45x100] [--forward-sizes 300x45x100]
"""

from __future__ import annotations

import argparse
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
from rgbdpose.kernels import exact_set_kernel, set_kernel  # noqa: E402

METHODS = {"exact": exact_set_kernel, "autograd": set_kernel}
MODES = ("fwd", "fwd+bwd sigma", "fwd+bwd y+sigma")
DTYPES = {"float32": torch.float32, "float64": torch.float64}


def parse_sizes(text: str) -> list[tuple[int, int, int]]:
    """``"40x20x16,100x45x100"`` -> ``[(40, 20, 16), (100, 45, 100)]`` (A x K x d)."""
    if not text:
        return []
    out = []
    for part in text.split(","):
        fields = part.lower().split("x")
        if len(fields) != 3 or not all(f.isdigit() and int(f) > 0 for f in fields):
            raise argparse.ArgumentTypeError(f"expected sizes as AxKxd[,AxKxd...], got {part!r}")
        out.append(tuple(int(f) for f in fields))
    return out


def inputs(size, dtype, device, seed=0):
    a, k, d = size
    g = torch.Generator().manual_seed(seed)
    y = torch.randn(a, k, d, generator=g, dtype=dtype)
    v = torch.rand(a, k, generator=g) > 0.2
    v[:, 0] = True
    w = torch.randn(a, a, generator=g, dtype=dtype)
    return y.to(device), v.to(device), w.to(device)


def run_once(method: str, mode: str, y, v, w, sigma0: float = 1.5) -> None:
    y = y.detach().requires_grad_(mode == "fwd+bwd y+sigma")
    s = torch.tensor(sigma0, dtype=y.dtype, device=y.device, requires_grad=True)
    loss = (w * METHODS[method](y, v, y, v, s)).sum()
    if mode != "fwd":
        loss.backward()
    if y.device.type == "cuda":
        torch.cuda.synchronize(y.device)


def timed(method, mode, y, v, w, repeats) -> float:
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_once(method, mode, y, v, w)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls)


def saved_bytes(method: str, y, v) -> int:
    """Bytes autograd keeps for backward (gradients w.r.t. y and sigma) beyond the inputs."""
    y = y.detach().requires_grad_(True)
    s = torch.tensor(1.5, dtype=y.dtype, device=y.device, requires_grad=True)
    own = {y.data_ptr(), v.data_ptr(), s.data_ptr()}
    seen: dict[tuple, int] = {}

    def pack(t):
        if t.data_ptr() not in own:
            seen[(t.data_ptr(), t.numel(), t.dtype)] = t.numel() * t.element_size()  # each storage once
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        METHODS[method](y, v, y, v, s)
    return sum(seen.values())


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def peak_memory_mb(method, size, dtype_name, device) -> float | None:
    """Peak memory growth (MB) of one ``fwd+bwd y+sigma`` call (CUDA allocator, or a fresh CPU process)."""
    if device.startswith("cuda"):
        y, v, w = inputs(size, DTYPES[dtype_name], device)
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
        run_once(method, "fwd+bwd y+sigma", y, v, w)
        return (torch.cuda.max_memory_allocated() - base) / 2**20
    if not Path("/proc/self/statm").exists():
        return None
    cmd = [sys.executable, str(Path(__file__).resolve()), "--memory-child", method,
           "--sizes", "x".join(map(str, size)), "--dtype", dtype_name]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"memory child {method} {size} failed:\n{proc.stderr[-2000:]}")
    return float(proc.stdout.strip().splitlines()[-1])


def _memory_child(method, size, dtype) -> None:
    small = inputs((3, 4, 5), dtype, "cpu")
    run_once(method, "fwd+bwd y+sigma", *small)  # warm-up: lazy initialisation is not the method's memory
    y, v, w = inputs(size, dtype, "cpu")
    base = _rss_mb()
    run_once(method, "fwd+bwd y+sigma", y, v, w)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    print(max(0.0, peak - base))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=parse_sizes, default=parse_sizes("40x20x16,100x45x100"),
                    help="AxKxd sizes for both methods, forward and backward (B = A, the training kernel)")
    ap.add_argument("--forward-sizes", type=parse_sizes, default=parse_sizes("300x45x100"),
                    help="AxKxd sizes for the exact function's forward only (one run)")
    ap.add_argument("--quick", action="store_true", help="a small size only (a smoke test: a few seconds)")
    ap.add_argument("--dtype", choices=sorted(DTYPES), default="float32")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-memory", action="store_true", help="skip the peak-memory runs")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "set_kernel_grad.json")
    ap.add_argument("--memory-child", choices=sorted(METHODS), default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    dtype = DTYPES[args.dtype]
    if args.memory_child is not None:
        return _memory_child(args.memory_child, args.sizes[0], dtype)
    if args.quick:
        args.sizes, args.forward_sizes, args.repeats = parse_sizes("20x10x8"), parse_sizes("60x20x16"), 1

    for method in METHODS:  # warm-up: first-call costs (BLAS start-up, lazy imports)
        for mode in MODES:
            run_once(method, mode, *inputs((3, 4, 5), dtype, args.device))
    rows = []
    for size in args.sizes:
        y, v, w = inputs(size, dtype, args.device)
        for method in METHODS:
            row = {"A": size[0], "K": size[1], "d": size[2], "method": method}
            row.update({f"{mode} s": timed(method, mode, y, v, w, args.repeats) for mode in MODES})
            row["saved_mb"] = saved_bytes(method, y, v) / 2**20
            row["peak_mb"] = None if args.no_memory else peak_memory_mb(method, size, args.dtype, args.device)
            rows.append(row)
    # Plain autograd's saved bytes per (A K)^2 pair element, from the largest size run, extrapolated.
    per_pair = [r["saved_mb"] / (r["A"] * r["K"]) ** 2 for r in rows if r["method"] == "autograd"]
    for size in args.forward_sizes:
        y, v, w = inputs(size, dtype, args.device)
        row = {"A": size[0], "K": size[1], "d": size[2], "method": "exact",
               "fwd s": timed("exact", "fwd", y, v, w, 1),
               "fwd+bwd sigma s": None, "fwd+bwd y+sigma s": None,
               "saved_mb": saved_bytes("exact", y, v) / 2**20, "peak_mb": None,
               "autograd_saved_mb_extrapolated": per_pair[-1] * (size[0] * size[1]) ** 2 if per_pair else None}
        rows.append(row)

    print(f"training kernel K(Y, Y), loss sum(W K); {args.dtype} on {args.device}, {torch.get_num_threads()} threads, "
          f"median of {args.repeats} runs (forward-only sizes: 1 run)")
    print(f"{'A x K x d':<14}{'method':<10}{'fwd s':>8}{'+bwd σ s':>10}{'+bwd y,σ s':>12}{'saved MB':>11}{'peak ΔMB':>10}")
    for r in rows:
        cells = [f"{r[f'{m} s']:.3f}" if r[f"{m} s"] is not None else "-" for m in MODES]
        peak = f"{r['peak_mb']:.0f}" if r["peak_mb"] is not None else "-"
        print(f"{r['A']}x{r['K']}x{r['d']:<6}".ljust(14) + f"{r['method']:<10}{cells[0]:>8}{cells[1]:>10}{cells[2]:>12}"
              f"{r['saved_mb']:>11.3f}{peak:>10}")
    notes = []
    ref = [r for r in rows if r["method"] == "autograd"]
    ex = [r for r in rows if r["method"] == "exact" and r["fwd+bwd y+sigma s"] is not None]
    for r in rows:
        if r.get("autograd_saved_mb_extrapolated") is not None:
            notes.append(f"{r['A']}x{r['K']}x{r['d']}: exact only, forward only, one run; plain "
                         f"autograd would keep about {r['autograd_saved_mb_extrapolated']:.0f} MB for backward "
                         f"(its saved bytes per feature pair at {ref[-1]['A']}x{ref[-1]['K']}x{ref[-1]['d']}, "
                         f"extrapolated), the exact function {r['saved_mb']:.2f} MB.")
    if ex:
        r = ex[-1]
        notes.append(f"at {r['A']}x{r['K']}x{r['d']} the exact feature backward makes fwd+bwd "
                     f"{r['fwd+bwd y+sigma s'] / r['fwd s']:.1f}x the forward's time (it recomputes the pair terms).")
    for n in notes:
        print("note:", n)
    result = {
        "meta": {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "torch": torch.__version__, "dtype": args.dtype,
                 "device": args.device, "threads": torch.get_num_threads(),
                 "machine": platform.processor() or platform.machine(), "repeats": args.repeats,
                 "peak_memory": "torch.cuda.max_memory_allocated growth" if args.device.startswith("cuda")
                 else "peak RSS growth of one fwd+bwd y+sigma call in a fresh process", "notes": notes},
        "rows": rows,
    }
    write_json(args.out, result)
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
