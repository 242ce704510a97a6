"""How the size of one chunk of pair terms sets the speed of the set kernels and the neighbour search.

The set kernels (``set_kernel``, ``exact_set_kernel``) and the exact neighbour search
(``knn_search``) work through their pairs in chunks whose size is bounded by a number of
elements (``rgbdpose.kernels.image.CHUNK_ELEMENTS``). This script times each at several bounds,
in one process, on random sets of the protocol's shape (n images x 45 features x 100
dimensions, about 10 % padding), and reports each bound's time as a ratio to the largest bound,
with the process's page faults and system time: a block above glibc's mmap threshold is mapped
fresh at every chunk and faulted in page by page, which shows up as system time, not as flops.

Every bound gives the same kernel up to float rounding; the largest difference is printed.

Usage::

    python benchmarks/set_kernel_chunks.py [--n 300] [--bounds 24,22,21,20] [--quick] [--out FILE]
"""

from __future__ import annotations

import argparse
import platform
import resource
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rgbdpose.atomic import write_json  # noqa: E402
from rgbdpose.embedding.knn import knn_search  # noqa: E402
from rgbdpose.kernels.exact import exact_set_kernel  # noqa: E402
from rgbdpose.kernels.image import CHUNK_ELEMENTS, set_kernel  # noqa: E402


def _measured(fn):
    """Wall seconds, system seconds and minor page faults of one call, and its result."""
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    return out, {"wall_s": wall, "sys_s": r1.ru_stime - r0.ru_stime, "minor_faults": r1.ru_minflt - r0.ru_minflt}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="training images (the embedded set's category size)")
    ap.add_argument("--k", type=int, default=45, help="features per image")
    ap.add_argument("--d", type=int, default=100, help="embedding dimensions")
    ap.add_argument("--bounds", default="24,22,21,20", help="log2 of the elements of one chunk, comma-separated")
    ap.add_argument("--quick", action="store_true", help="60 images, bounds 2^20 and 2^18 (a smoke test)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "set_kernel_chunks.json"))
    a = ap.parse_args(argv)
    if a.quick:
        a.n, a.bounds = 60, "20,18"
    bounds = sorted((int(x) for x in a.bounds.split(",")), reverse=True)
    g = torch.Generator().manual_seed(0)
    y = 0.1 * torch.randn(a.n, a.k, a.d, generator=g)
    v = torch.rand(a.n, a.k, generator=g) > 0.1
    sigma = torch.tensor([1.0])
    queries = torch.randn(a.n // 2 * a.k, 2 * a.d, generator=g)
    database = torch.randn(a.n * a.k, 2 * a.d, generator=g)
    rows, ref = [], None
    for b in bounds:
        chunk = max(1, (1 << b) // (a.k * a.n * a.k))
        K, plain = _measured(lambda: set_kernel(y, v, y, v, sigma, chunk_size=chunk))
        s = torch.tensor(1.0, requires_grad=True)
        _, exact = _measured(lambda: exact_set_kernel(y, v, y, v, s, chunk_size=chunk).sum().backward())
        _, knn = _measured(lambda: knn_search(queries, database, 10, chunk_elements=1 << b))
        ref = K if ref is None else ref
        rows.append({"log2_elements": b, "images_per_chunk": chunk, "set_kernel": plain,
                     "exact_fwd_bwd_sigma": exact, "knn_search": knn, "max_abs_diff": float((K - ref).abs().max())})
    base = rows[0]
    print(f"chunk bounds, n={a.n} x {a.k} x {a.d}, {platform.node()}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads (package default 2^{CHUNK_ELEMENTS.bit_length() - 1})")
    print(f"{'bound':>7}{'imgs':>6}{'set_kernel s':>14}{'ratio':>7}{'exact s':>9}{'ratio':>7}{'knn s':>8}{'ratio':>7}"
          f"{'sys s':>7}{'faults':>9}{'max diff':>10}")
    for r in rows:
        tot_sys = sum(r[k]["sys_s"] for k in ("set_kernel", "exact_fwd_bwd_sigma", "knn_search"))
        faults = sum(r[k]["minor_faults"] for k in ("set_kernel", "exact_fwd_bwd_sigma", "knn_search"))
        ratio = {k: r[k]["wall_s"] / base[k]["wall_s"] for k in ("set_kernel", "exact_fwd_bwd_sigma", "knn_search")}
        r["ratio_to_largest"] = ratio
        print(f"{'2^' + str(r['log2_elements']):>7}{r['images_per_chunk']:>6}{r['set_kernel']['wall_s']:>14.3f}"
              f"{ratio['set_kernel']:>7.2f}{r['exact_fwd_bwd_sigma']['wall_s']:>9.3f}{ratio['exact_fwd_bwd_sigma']:>7.2f}"
              f"{r['knn_search']['wall_s']:>8.3f}{ratio['knn_search']:>7.2f}{tot_sys:>7.2f}{faults:>9d}{r['max_abs_diff']:>10.1e}")
    out = {"rows": rows, "n": a.n, "k": a.k, "d": a.d, "package_log2_elements": CHUNK_ELEMENTS.bit_length() - 1,
           "machine": {"node": platform.node(), "processor": platform.processor(), "threads": torch.get_num_threads(),
                       "torch": torch.__version__, "date": time.strftime("%Y-%m-%d")}}
    write_json(Path(a.out), out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
