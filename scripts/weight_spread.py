"""The spread of each method's kernel weight over renders, per category (issue 35's variance measure).

For every method with weights in the runs' ``metrics.json``, the standard deviation over renders of
η_depth in each category, then its median over categories, and the share of weights on a simplex
corner (η_depth < 0.01 or > 0.99)::

    python scripts/weight_spread.py runs/panel-v3-confirmation/default [more folders...]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np


def spreads(folders: list[Path]) -> dict[str, dict]:
    per = defaultdict(lambda: defaultdict(list))  # method -> category -> [η_depth per render]
    for folder in folders:
        for f in sorted(folder.glob("seed-*/metrics.json")):
            for method, cats in json.loads(f.read_text()).get("weights", {}).items():
                for cat, w in cats.items():
                    per[method][cat].append(float(w["depth"]))
    out = {}
    for method, cats in per.items():
        sd = [np.std(v, ddof=1) for v in cats.values() if len(v) > 1]
        allw = np.concatenate([np.asarray(v) for v in cats.values()])
        out[method] = {"renders": max(len(v) for v in cats.values()), "categories": len(cats),
                       "median_sd": float(np.median(sd)) if sd else float("nan"),
                       "corner_share": float(np.mean((allw < 0.01) | (allw > 0.99)))}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path, help="folders of seed-*/ runs (one variant of a panel)")
    a = ap.parse_args(argv)
    missing = [str(p) for p in a.folders if not p.is_dir()]
    if missing:
        print(f"error: not a folder: {', '.join(missing)}", file=sys.stderr)
        return 2
    s = spreads(a.folders)
    if not s:
        print("error: no seed-*/metrics.json with kernel weights under the folders", file=sys.stderr)
        return 2
    print("| method | renders | categories | median over categories of sd(η_depth) over renders | share on a corner |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for m, v in sorted(s.items()):
        print(f"| {m} | {v['renders']} | {v['categories']} | {v['median_sd']:.3f} | {100 * v['corner_share']:.0f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
