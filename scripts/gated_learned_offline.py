"""mkl-gated-learned scored offline on runs that hold mkl-gated and mkl-learned (issue 35, development).

mkl-gated-learned's prediction for a category is mkl-gated's where the gate closed a kernel (its weight
is then exactly 0, and both methods are the one kernel's ridge at the configured λ) and mkl-learned's
where both kernels passed (the same descent, to the bit: ``tests/test_regression_gate.py``). So a run
with both methods gives the method's test predictions exactly, without running it::

    python scripts/gated_learned_offline.py runs/panel-v5-confirmation
    # the gate's decisions from other runs of the same renders (their MKL-F predictions must agree):
    python scripts/gated_learned_offline.py runs/v5-dev-gate --learned-from runs/panel-v3-confirmation \\
        runs/panel-v4-confirmation

Prints, per variant, the pooled differences (three-level panel bootstrap, 500 replicates) of
mkl-gated-learned against gsGB and MKL-F, and of mkl-learned and mkl-gated against gsGB.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from rgbdpose.evaluation.metrics import pose_accuracy
from rgbdpose.evaluation.pooled import panel_bootstrap


def _load(run: Path):
    pred, true, cat = defaultdict(dict), {}, {}
    with open(run / "predictions.csv") as fh:
        for row in csv.DictReader(fh):
            key = row["path"].split("rgbd-dataset/")[-1]  # the frame, whichever cache it was read from
            pred[row["method"]][key] = float(row["pred_deg"])
            true[key], cat[key] = float(row["true_deg"]), row["category"]
    return pred, true, cat


def compose(gate_run: Path, learned_run: Path) -> tuple[dict, list, list]:
    """Per-image accuracies (%) of gsGB, MKL-F, MKL-learned, MKL-gated and the composed MKL-gated-learned."""
    closed = {c: min(w["rgb"], w["depth"]) == 0.0
              for c, w in json.loads((gate_run / "metrics.json").read_text())["weights"]["MKL-gated"].items()}
    pg, true, cat = _load(gate_run)
    pl, true_l, _ = _load(learned_run) if learned_run != gate_run else (pg, true, cat)
    paths = sorted(true)
    if paths != sorted(true_l):
        raise SystemExit(f"{gate_run} and {learned_run} have different test images")
    gap = max(abs(pg["MKL-F"][p] - pl["MKL-F"][p]) for p in paths)
    if gap > 1e-3:
        raise SystemExit(f"{gate_run} and {learned_run}: MKL-F's predictions differ by {gap:.4f}°, not the same kernels")
    t = np.array([true[p] for p in paths])
    acc = {m: pose_accuracy(np.array([src[m][p] for p in paths]), t)
           for m, src in (("gsGB", pl), ("MKL-F", pl), ("MKL-learned", pl), ("MKL-gated", pg))}
    acc["MKL-gated-learned"] = pose_accuracy(
        np.array([pg["MKL-gated"][p] if closed[cat[p]] else pl["MKL-learned"][p] for p in paths]), t)
    return acc, [gate_run.name] * len(paths), [cat[p] for p in paths]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("panel", type=Path, help="runs with MKL-gated: <variant>/seed-<s>/")
    ap.add_argument("--learned-from", type=Path, nargs="*", default=[],
                    help="panels holding MKL-learned for the same <variant>/seed-<s> (default: the same runs)")
    a = ap.parse_args(argv)
    if not a.panel.is_dir():
        print(f"error: {a.panel} is not a folder", file=sys.stderr)
        return 2
    pairs = [("MKL-gated-learned", "gsGB"), ("MKL-gated-learned", "MKL-F"), ("MKL-learned", "gsGB"), ("MKL-gated", "gsGB")]
    for vdir in sorted(p for p in a.panel.iterdir() if p.is_dir()):
        acc, renders, cats = defaultdict(list), [], []
        for run in sorted(p for p in vdir.glob("seed-*") if (p / "metrics.json").is_file()):
            sources = [d / vdir.name / run.name for d in a.learned_from] or [run]
            src = next((s for s in sources if (s / "predictions.csv").is_file()), None)
            if src is None:
                continue
            got, r, c = compose(run, src)
            for k, v in got.items():
                acc[k].append(v)
            renders += r
            cats += c
        if not renders:
            continue
        acc = {k: np.concatenate(v) for k, v in acc.items()}
        cells = []
        for m, b in pairs:
            r = panel_bootstrap(acc[m], acc[b], renders, cats, n_boot=500)
            cells.append(f"{m} − {b} {r['diff']:+.2f} [{r['low']:+.2f}, {r['high']:+.2f}]")
        print(f"{vdir.name} ({len(set(renders))} renders): " + " | ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
