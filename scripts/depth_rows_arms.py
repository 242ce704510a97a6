"""Development (issue 35): kernels.train_rows=depth-out-of-sample against the in-sample rows, render by render.

The depth-out-of-sample arm is ``runs/v7-dev-depthrows`` (``configs/protocol/v7-dev-depthrows.yaml``); the
in-sample arm is the same renders' runs of panel-v5's (seeds < 700) and panel-v6's confirmation panels,
whose settings are otherwise the same (gsGB's predictions agree to 0°, printed). Prints pooled differences
(three-level panel bootstrap, 500 replicates)::

    python scripts/depth_rows_arms.py
"""
import csv
from collections import defaultdict
from pathlib import Path
import numpy as np
from rgbdpose.evaluation.metrics import pose_accuracy
from rgbdpose.evaluation.pooled import panel_bootstrap

def load(run):
    pred = defaultdict(dict); true = {}; cat = {}
    for row in csv.DictReader(open(run / "predictions.csv")):
        k = row["path"].split("rgbd-dataset/")[-1]
        pred[row["method"]][k] = float(row["pred_deg"]); true[k] = float(row["true_deg"]); cat[k] = row["category"]
    return pred, true, cat

for variant in ["shape-only-oos20", "default"]:
    A = defaultdict(list); R = []; C = []
    for run in sorted(p for p in Path(f"runs/v7-dev-depthrows/{variant}").glob("seed-*") if (p / "metrics.json").is_file()):
        seed = int(run.name.split("-")[1])
        base = Path(f"runs/panel-v{5 if seed < 700 else 6}-confirmation/{variant}/{run.name}")
        pn, t, cat = load(run); pb, tb, _ = load(base)
        paths = sorted(t); tt = np.array([t[p] for p in paths])
        g = max(abs(pn["gsGB"][p] - pb["gsGB"][p]) for p in paths)
        for m in ("gsGB", "dHOG", "MKL-F", "MKL-learned"):
            A[m + "|new"].append(pose_accuracy(np.array([pn[m][p] for p in paths]), tt))
            A[m + "|old"].append(pose_accuracy(np.array([pb[m][p] for p in paths]), tt))
        A["MKL-gated-learned|new"].append(pose_accuracy(np.array([pn["MKL-gated-learned"][p] for p in paths]), tt))
        R += [run.name] * len(paths); C += [cat[p] for p in paths]
        print(variant, run.name, "gsGB max diff between arms", round(g, 6))
    A = {k: np.concatenate(v) for k, v in A.items()}
    for a, b in [("MKL-F|new", "gsGB|new"), ("MKL-F|old", "gsGB|old"), ("MKL-learned|new", "gsGB|new"), ("MKL-learned|old", "gsGB|old"),
                 ("MKL-gated-learned|new", "gsGB|new"), ("MKL-F|new", "MKL-F|old"), ("dHOG|new", "dHOG|old")]:
        r = panel_bootstrap(A[a], A[b], R, C, n_boot=500)
        print(f"  {variant} {a} - {b}: {r['diff']:+.2f} [{r['low']:+.2f}, {r['high']:+.2f}]")
    print("  mean dHOG new/old", round(A["dHOG|new"].mean(), 2), round(A["dHOG|old"].mean(), 2))
