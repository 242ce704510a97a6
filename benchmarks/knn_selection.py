"""What the neighbour search's selection costs: torch.topk against the segmented ``smallest_k``.

The exact search (``rgbdpose.embedding.knn.knn_search``) computes a chunk of squared distances
(310 queries against a category's 13 500 training features by default) and then selects each
row's k = 10 smallest, once over the whole row and once within each block (a training video).
``smallest_k`` returns torch.topk's entries in torch.topk's order (tested; rows with a tie go
to torch.topk itself) by selecting among the segments whose minima are smallest. This script
times, in one process on random data of those shapes:

- the selection alone, torch.topk against ``smallest_k``, on a full row and on a block's half;
- the whole search of one category (features against themselves with two blocks, and a test
  video's queries against them), with the segmented selection switched off
  (``_TOPK_PLAIN_BELOW`` raised: torch.topk for every selection) and on. Both merge the blocks'
  lists into the full one, so the reference is not the search as it was before the change (which
  also ran torch.topk over the whole row); the panel benchmark times that end to end.

Each line is the median of ``--repeats`` calls of each, taken in turn; the ratio is the
reference's time over the new one's. Equality of the results is checked and printed.

Usage::

    python benchmarks/knn_selection.py [--repeats 5] [--quick] [--out FILE]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import rgbdpose.embedding.knn as knn  # noqa: E402
from rgbdpose.atomic import write_json  # noqa: E402


def _paired(reference, new, repeats: int):
    """Median seconds of ``reference()`` and of ``new()``, called in turn (ABAB: a drift of the
    machine's speed falls on both), and their last results."""
    a, b = reference(), new()  # warm-up
    ta, tb = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        a = reference()
        ta.append(time.perf_counter() - t)
        t = time.perf_counter()
        b = new()
        tb.append(time.perf_counter() - t)
    return statistics.median(ta), statistics.median(tb), a, b


def _search(x, q, groups, blocks, k):
    return knn.knn_search(x, x, k, groups, groups, database_blocks=blocks), knn.knn_search(q, x, k)


def _same(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    if isinstance(a, knn.BlockNeighbours):
        return all(_same(getattr(a, f), getattr(b, f)) for f in ("sq_dist", "index", "search_dist", "complete"))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[key], b[key]) for key in a)
    return all(_same(u, v) for u, v in zip(a, b))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="a small category (a smoke run, not a measurement)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "knn_selection.json"))
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    n_img, per, dim, k = (60, 45, 204, 10) if a.quick else (300, 45, 204, 10)
    m = n_img * per
    g = torch.Generator().manual_seed(0)
    x = torch.randn(m, dim, generator=g).abs().square()  # non-negative, skewed, as descriptors are
    q = torch.randn(m // 2, dim, generator=g).abs().square()
    groups = torch.arange(m) // per
    blocks = (groups >= n_img // 2).long()  # two training videos
    rows = max(1, (1 << 22) // m)  # the search's chunk
    d2 = knn._search_sq_dist(x[:rows], knn._augmented(x, database_side=True))
    results = []
    for name, block in (("full row", d2), ("one block", d2[:, : m // 2])):
        t_ref, t_new, ref, got = _paired(lambda b=block: torch.topk(b, k, dim=1, largest=False),
                                         lambda b=block: knn.smallest_k(b, k), a.repeats)
        results.append({"what": f"select {k} of {block.shape[1]} ({name}), {rows} rows", "reference_s": t_ref,
                        "new_s": t_new, "ratio": t_ref / t_new, "same": _same(ref, got)})
    plain = knn._TOPK_PLAIN_BELOW

    def with_topk():
        knn._TOPK_PLAIN_BELOW = 1 << 62
        try:
            return _search(x, q, groups, blocks, k)
        finally:
            knn._TOPK_PLAIN_BELOW = plain

    t_ref, t_new, ref, got = _paired(with_topk, lambda: _search(x, q, groups, blocks, k), a.repeats)
    results.append({"what": f"one category's searches ({m} features x2 blocks, {m // 2} test queries)",
                    "reference_s": t_ref, "new_s": t_new, "ratio": t_ref / t_new, "same": _same(ref, got)})
    print(f"{'what':<62} {'topk s':>9} {'new s':>9} {'ratio':>6}  same")
    for r in results:
        print(f"{r['what']:<62} {r['reference_s']:>9.4f} {r['new_s']:>9.4f} {r['ratio']:>6.2f}  {r['same']}")
    out = {"quick": a.quick, "repeats": a.repeats, "threads": 1, "results": results,
           "machine": platform.processor() or platform.machine(), "torch": torch.__version__}
    write_json(Path(a.out), out)
    print(f"wrote {a.out}")
    return 0 if all(r["same"] for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
