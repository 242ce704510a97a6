"""Development (issue 35): kernels.train_rows=depth-out-of-sample against the in-sample rows, render by render.

The depth-out-of-sample arm is ``runs/v7-dev-depthrows`` (``configs/protocol/v7-dev-depthrows.yaml``); the
in-sample arm is the same renders' runs of panel-v5's (seeds < 700) and panel-v6's confirmation panels,
whose settings are otherwise the same (gsGB's predictions agree to 0°, printed). Prints pooled differences
(three-level panel bootstrap, 500 replicates)::

    python scripts/depth_rows_arms.py
"""
from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from rgbdpose.evaluation.metrics import pose_accuracy
from rgbdpose.evaluation.pooled import panel_bootstrap

#: the pairs printed per variant: "<method>|new" is the depth-out-of-sample arm, "|old" the in-sample one
PAIRS = [("MKL-F|new", "gsGB|new"), ("MKL-F|old", "gsGB|old"), ("MKL-learned|new", "gsGB|new"),
         ("MKL-learned|old", "gsGB|old"), ("MKL-gated-learned|new", "gsGB|new"), ("MKL-F|new", "MKL-F|old"),
         ("dHOG|new", "dHOG|old")]


def load(run: Path):
    """``(predictions {method: {frame: deg}}, truth {frame: deg}, category {frame: name})`` of a run."""
    pred, true, cat = defaultdict(dict), {}, {}
    with open(run / "predictions.csv") as fh:
        for row in csv.DictReader(fh):
            k = row["path"].split("rgbd-dataset/")[-1]
            pred[row["method"]][k] = float(row["pred_deg"])
            true[k], cat[k] = float(row["true_deg"]), row["category"]
    return pred, true, cat


def compare(variant: str, new_panel: Path = Path("runs/v7-dev-depthrows")) -> None:
    acc, renders, cats = defaultdict(list), [], []
    for run in sorted(p for p in (new_panel / variant).glob("seed-*") if (p / "metrics.json").is_file()):
        seed = int(run.name.split("-")[1])
        base = Path(f"runs/panel-v{5 if seed < 700 else 6}-confirmation/{variant}/{run.name}")
        new, true, cat = load(run)
        old, _, _ = load(base)
        paths = sorted(true)
        t = np.array([true[p] for p in paths])
        gap = max(abs(new["gsGB"][p] - old["gsGB"][p]) for p in paths)
        for m in ("gsGB", "dHOG", "MKL-F", "MKL-learned"):
            acc[m + "|new"].append(pose_accuracy(np.array([new[m][p] for p in paths]), t))
            acc[m + "|old"].append(pose_accuracy(np.array([old[m][p] for p in paths]), t))
        acc["MKL-gated-learned|new"].append(pose_accuracy(np.array([new["MKL-gated-learned"][p] for p in paths]), t))
        renders += [run.name] * len(paths)
        cats += [cat[p] for p in paths]
        print(variant, run.name, "gsGB max diff between arms", round(gap, 6))
    if not renders:
        print(f"{variant}: no runs under {new_panel / variant}", file=sys.stderr)
        return
    acc = {k: np.concatenate(v) for k, v in acc.items()}
    for a, b in PAIRS:
        r = panel_bootstrap(acc[a], acc[b], renders, cats, n_boot=500)
        print(f"  {variant} {a} - {b}: {r['diff']:+.2f} [{r['low']:+.2f}, {r['high']:+.2f}]")
    print("  mean dHOG new/old", round(acc["dHOG|new"].mean(), 2), round(acc["dHOG|old"].mean(), 2))


def main() -> int:
    for variant in ("shape-only-oos20", "default"):
        compare(variant)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
