"""What the held-out training data says about kernel weights, beside what the test video gives (issue 35).

For every run of a panel folder (``OUT/<variant>/seed-<s>/``, made with ``report.weight_sweep_points``
> 1) and every category, the fixed-η sweep gives the held-out training error and the test accuracy at
each η_rgb of the grid. This prints, per variant:

* the η_rgb the held-out folds pick (least held-out error) and the one the test video would pick (the
  oracle), and the test accuracy at each: can a choice of η on the training videos work here at all?
* the correlation over η of held-out error and test error, pooled over categories;
* the single kernels' held-out and test errors side by side (η_rgb = 1 and 0: gsGB and dHOG);
* what ``mkl-select`` chose per category (rgb, depth or fused);
* ``--from-f``: a second table, seen from MKL-F's weights (the closed form that learned MKL is measured
  against): the test accuracy at MKL-F's η, at the folds' pick and at the test's own pick (the room
  any weighting has), and whether the held-out error's slope at MKL-F's η points the way the test
  accuracy rises (a learned η descends that slope from MKL-F's; if the two agree no more often than
  chance, descending it cannot beat MKL-F on average).

Writes a Markdown table to ``--out`` (atomically) and prints it::

    python scripts/weighting_diagnostics.py runs/weighting-dev --out docs/results/weighting-dev-diagnostics.md
    python scripts/weighting_diagnostics.py runs/panel-v5-confirmation --from-f
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from rgbdpose.atomic import write_text
from rgbdpose.evaluation.metrics import pose_accuracy


def _group_rows(run: Path) -> list[dict]:
    rows = []
    metrics = json.loads((run / "metrics.json").read_text())
    weights = metrics.get("weights", {})
    select = weights.get("MKL-select", {})
    for f in sorted((run / "groups").glob("*.pt")):
        r = torch.load(f, weights_only=True)["result"]
        sw = r.get("sweep")
        if sw is None or "heldout" not in sw:
            continue
        eta = sw["eta"].numpy()
        true = np.asarray(r["test"]["poses"], dtype=np.float64)
        acc = np.stack([pose_accuracy(p, true).mean() for p in sw["pred"].numpy()])  # (len(eta),)
        held = sw["heldout"].numpy()  # degrees
        w = select.get(r["group"])
        pick = None if w is None else ("rgb" if w["depth"] == 0.0 else "depth" if w["rgb"] == 0.0 else "fused")
        eta_of = {k: weights[k][r["group"]]["rgb"] for k in ("MKL-F", "MKL-learned")
                  if r["group"] in weights.get(k, {})}
        rows.append({"group": r["group"], "eta": eta, "acc": acc, "held": held, "select": pick,
                     "eta_f": eta_of.get("MKL-F"), "eta_learned": eta_of.get("MKL-learned")})
    return rows


def summarise(rows: list[dict]) -> dict:
    eta = rows[0]["eta"]
    i_held = [int(np.argmin(r["held"])) for r in rows]
    i_test = [int(np.argmax(r["acc"])) for r in rows]
    acc_at = lambda idx: float(np.mean([r["acc"][i] for r, i in zip(rows, idx)]))  # noqa: E731
    one = int(np.argmin(np.abs(eta - 1.0)))
    zero = int(np.argmin(np.abs(eta)))
    # test error (100 - accuracy) against held-out error over the grid's η_rgb > 0 (η_rgb = 0, depth
    # alone, is far from either optimum and would make any pair of curves correlate), per category
    # centred so that the correlation is about the η profile, not the category's difficulty
    fused = eta > 0
    h = np.concatenate([r["held"][fused] - r["held"][fused].mean() for r in rows])
    t = np.concatenate([(100 - r["acc"][fused]) - (100 - r["acc"][fused]).mean() for r in rows])
    corr = float(np.corrcoef(h, t)[0, 1]) if h.std() > 0 and t.std() > 0 else float("nan")
    picks = [r["select"] for r in rows if r["select"]]
    return {
        "categories": len(rows),
        "eta_heldout": float(np.mean([eta[i] for i in i_held])),
        "eta_test": float(np.mean([eta[i] for i in i_test])),
        "eta_gap": float(np.mean([abs(eta[a] - eta[b]) for a, b in zip(i_held, i_test)])),
        "acc_at_heldout_eta": acc_at(i_held),
        "acc_at_test_eta": acc_at(i_test),
        "acc_rgb": acc_at([one] * len(rows)),
        "heldout_rgb_deg": float(np.mean([r["held"][one] for r in rows])),
        "heldout_depth_deg": float(np.mean([r["held"][zero] for r in rows])),
        "test_rgb_deg": float(np.mean([180 * (1 - r["acc"][one] / 100) for r in rows])),
        "test_depth_deg": float(np.mean([180 * (1 - r["acc"][zero] / 100) for r in rows])),
        "corr": corr,
        "select": {k: picks.count(k) for k in ("rgb", "depth", "fused")},
    }


#: half-width (in η_rgb) of the central difference that gives a curve's slope at MKL-F's η
SLOPE_STEP = 0.05


def from_f(rows: list[dict]) -> dict:
    """Seen from MKL-F's η_rgb, per category (rows with ``eta_f``; curves linearly interpolated).

    ``agree`` is the share of categories, among those where both slopes are non-zero, in which
    descending the held-out error from η_F (what a learned η does) moves η the way the test accuracy
    rises; ``binom_p`` its two-sided binomial p-value against one half.
    """
    from scipy.stats import binomtest

    rows = [r for r in rows if r.get("eta_f") is not None]
    if not rows:
        return {"categories": 0}
    at = lambda r, key, x: float(np.interp(np.clip(x, 0.0, 1.0), r["eta"], r[key]))  # noqa: E731
    acc_f = np.array([at(r, "acc", r["eta_f"]) for r in rows])
    acc_held = np.array([r["acc"][int(np.argmin(r["held"]))] for r in rows])
    acc_test = np.array([r["acc"].max() for r in rows])
    d_held = np.array([at(r, "held", r["eta_f"] + SLOPE_STEP) - at(r, "held", r["eta_f"] - SLOPE_STEP) for r in rows])
    d_test = np.array([at(r, "acc", r["eta_f"] + SLOPE_STEP) - at(r, "acc", r["eta_f"] - SLOPE_STEP) for r in rows])
    both = (d_held != 0) & (d_test != 0)
    agree = int(np.sum(np.sign(-d_held[both]) == np.sign(d_test[both])))
    n = int(both.sum())
    learned = [r for r in rows if r.get("eta_learned") is not None]
    return {
        "categories": len(rows),
        "eta_f": float(np.mean([r["eta_f"] for r in rows])),
        "acc_at_f": float(acc_f.mean()),
        "acc_at_heldout_pick_minus_f": float((acc_held - acc_f).mean()),
        "acc_at_test_pick_minus_f": float((acc_test - acc_f).mean()),
        "agree": agree / n if n else float("nan"),
        "agree_n": n,
        "binom_p": float(binomtest(agree, n, 0.5).pvalue) if n else float("nan"),
        "learned_minus_f_on_curve": (float(np.mean([at(r, "acc", r["eta_learned"]) - at(r, "acc", r["eta_f"])
                                                    for r in learned])) if learned else float("nan")),
    }


def _variant_rows(panel: Path):
    for vdir in sorted(p for p in panel.iterdir() if p.is_dir()):
        runs = sorted(p for p in vdir.glob("seed-*") if (p / "metrics.json").is_file())
        rows = [r for run in runs for r in _group_rows(run)]
        if rows:
            yield vdir.name, runs, rows


def table_from_f(panel: Path) -> str:
    out = ["| variant | renders | cat. | mean η_rgb MKL-F | acc at η_F | folds' pick − η_F | test's pick − η_F (room) | "
           "held-out slope points the test's way | binomial p | learned η − η_F on the test curve |",
           "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, runs, rows in _variant_rows(panel):
        s = from_f(rows)
        if not s["categories"]:
            continue
        out.append(f"| {name} | {len(runs)} | {s['categories']} | {s['eta_f']:.2f} | {s['acc_at_f']:.2f} | "
                   f"{s['acc_at_heldout_pick_minus_f']:+.2f} | {s['acc_at_test_pick_minus_f']:+.2f} | "
                   f"{s['agree'] * 100:.0f} % of {s['agree_n']} | {s['binom_p']:.2f} | "
                   f"{s['learned_minus_f_on_curve']:+.2f} |")
    return "\n".join(out) + "\n"


def table(panel: Path) -> str:
    out = ["| variant | renders | cat. | η_rgb held-out pick | η_rgb test pick | mean \\|gap\\| | acc at held-out η | "
           "acc at test η (oracle) | acc gsGB | held-out err gsGB / dHOG (°) | test err gsGB / dHOG (°) | "
           "corr(held-out, test) over η > 0 | mkl-select rgb / depth / fused |",
           "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, runs, rows in _variant_rows(panel):
        s = summarise(rows)
        out.append(f"| {name} | {len(runs)} | {s['categories']} | {s['eta_heldout']:.2f} | {s['eta_test']:.2f} | "
                   f"{s['eta_gap']:.2f} | {s['acc_at_heldout_eta']:.2f} | {s['acc_at_test_eta']:.2f} | {s['acc_rgb']:.2f} | "
                   f"{s['heldout_rgb_deg']:.1f} / {s['heldout_depth_deg']:.1f} | {s['test_rgb_deg']:.1f} / "
                   f"{s['test_depth_deg']:.1f} | {s['corr']:+.2f} | "
                   f"{s['select']['rgb']} / {s['select']['depth']} / {s['select']['fused']} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("panel", type=Path, help="a panel folder: <variant>/seed-<s>/ runs with report.weight_sweep_points > 1")
    ap.add_argument("--out", type=Path, default=None, help="write the Markdown table here too")
    ap.add_argument("--from-f", action="store_true", help="the table seen from MKL-F's weights instead")
    a = ap.parse_args(argv)
    if not a.panel.is_dir():
        print(f"error: {a.panel} is not a folder", file=sys.stderr)
        return 2
    text = table_from_f(a.panel) if a.from_f else table(a.panel)
    if text.count("\n") <= 2:
        print(f"error: no run under {a.panel} has a weight sweep with held-out errors (report.weight_sweep_points > 1)",
              file=sys.stderr)
        return 2
    print(text, end="")
    if a.out:
        write_text(a.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
