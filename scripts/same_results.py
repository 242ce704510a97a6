"""Do two runs give the same results? Every method's metrics and every test prediction, to a tolerance.

    python scripts/same_results.py RUN_A RUN_B [--tol 1e-9]

For refactorings that must not change a number: it compares the two runs' ``metrics.json`` (every
method's median, mean, per-category mean and std, and the chosen hyperparameters and weights) and
``predictions.csv`` (each method's prediction per test image, by frame name, circularly), prints
the largest difference of each, and exits 1 if one exceeds ``--tol`` (predictions.csv keeps three
decimals, so its predictions are compared to 5e-4 degrees).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path


def _numbers(d, prefix=""):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _numbers(v, f"{prefix}{k}/")
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _numbers(v, f"{prefix}{i}/")
    elif isinstance(d, (int, float)) and not isinstance(d, bool):
        yield prefix.rstrip("/"), float(d)


def _metrics(run: Path) -> dict:
    m = json.loads((run / "metrics.json").read_text())
    keep = {k: m[k] for k in ("methods", "hyperparameters", "weights", "significance", "collapse") if k in m}
    return dict(_numbers(keep))


def _predictions(run: Path) -> dict:
    out = {}
    with open(run / "predictions.csv") as fh:
        for r in csv.DictReader(fh):
            out[(r["path"].rsplit("/", 1)[-1], r["method"])] = float(r["pred_deg"])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--tol", type=float, default=1e-9)
    a = ap.parse_args(argv)
    ma, mb = _metrics(Path(a.a)), _metrics(Path(a.b))
    if set(ma) != set(mb):
        print(f"metrics differ in their keys: {sorted(set(ma) ^ set(mb))[:10]}")
        return 1
    gap_m, where_m = max(((abs(ma[k] - mb[k]) if math.isfinite(ma[k]) or math.isfinite(mb[k]) else 0.0, k)
                          for k in ma), default=(0.0, ""))
    pa, pb = _predictions(Path(a.a)), _predictions(Path(a.b))
    if set(pa) != set(pb):
        print(f"predictions differ in their rows: {len(set(pa) ^ set(pb))} rows")
        return 1
    gap_p, where_p = max(((abs((pa[k] - pb[k] + 180.0) % 360.0 - 180.0), k) for k in pa), default=(0.0, ""))
    print(f"metrics.json: {len(ma)} numbers, largest difference {gap_m:.3g} ({where_m})")
    print(f"predictions.csv: {len(pa)} predictions, largest difference {gap_p:.3g} degrees ({where_p})")
    ok = gap_m <= a.tol and gap_p <= max(a.tol, 5e-4)
    print("same results" if ok else "DIFFERENT results")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
