"""Score rules over weightings offline, from traced runs (``scripts/select_trace.py``), on the test videos.

A development tool (issue 35). Every rule chooses, per category of a run, one of three candidates
(0: the visual kernel alone, gsGB; 1: the depth kernel alone, dHOG; 2: the F-measure fusion, MKL-F)
from the candidates' held-out errors on the training folds; the test accuracy of a choice is that
method's in the same run (λ fixed, so a candidate's fit is that method's fit). Rules:

* ``margin:m``: ``mkl-select`` as shipped (:func:`rgbdpose.regression.weighting.alignment.one_se_choice`):
  the single kernel of least held-out error, unless the fusion beats it by more than m standard
  errors of the paired per-image difference.
* ``ref:d:m``: the visual kernel is the reference unless the depth kernel beats it by more than d
  standard errors; then the fusion if it beats that reference by more than m standard errors.
* ``chance:z:m``: a kernel is informative when its held-out error is below chance (90°) by more
  than z standard errors; one informative kernel alone is chosen; otherwise ``margin:m``
  (m = -inf: the fusion).
* ``pooled:m``: one decision per run: ``margin:m`` on the held-out images of every category
  together (each category then uses its own candidate of the chosen kind).
* ``pooledref:m``: the reference single kernel chosen once per run (least held-out error over
  every category's images), the fusion step per category as ``margin:m``.

Prints, per variant and rule, the pooled difference to gsGB and to MKL-F (the three-level panel
bootstrap's interval) and writes the table as Markdown and JSON (atomically)::

    python scripts/select_rules.py runs/v4-trace --out docs/results/v4-dev-rules
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import torch

from rgbdpose.atomic import write_text
from rgbdpose.evaluation.pooled import panel_bootstrap
from rgbdpose.regression.weighting.alignment import one_se_choice
from rgbdpose.report.compare import load_run

METHODS = ("gsGB", "dHOG", "MKL-F")


def load_traced(panel: Path) -> dict:
    """variant -> list of (seed, {category: (errors (3, n) tensor, {method: (m,) test accuracy})})."""
    out: dict = {}
    for trace in sorted(panel.glob("*/seed-*/select_trace.json")):
        run = load_run(trace.parent)
        cats = run.predictions.categories
        acc = {m: run.predictions.accuracy(m) for m in METHODS}
        groups = {}
        for rec in json.loads(trace.read_text()):
            c = rec["category"]
            groups[c] = (torch.tensor(rec["errors"], dtype=torch.float64), {m: acc[m][cats == c] for m in METHODS})
        out.setdefault(trace.parent.parent.name, []).append((int(trace.parent.name.split("-")[1]), groups))
    if not out:
        raise FileNotFoundError(f"{panel}: no <variant>/seed-<s>/select_trace.json (run scripts/select_trace.py)")
    return out


def _beats(errors: torch.Tensor, a: int, b: int, margin: float) -> bool:
    """Does candidate ``a`` beat ``b`` on the held-out images by more than ``margin`` SEs?"""
    d = errors[b] - errors[a]
    se = float(d.std(correction=1) / math.sqrt(d.numel()))
    return float(d.mean()) > margin * se


def _informative(err: torch.Tensor, z: float) -> bool:
    """Is a kernel's mean held-out error below chance (90°, a yaw error uniform on [0, 180]) by more
    than ``z`` standard errors?"""
    se = float(err.std(correction=1) / math.sqrt(err.numel()))
    return 90.0 - float(err.mean()) > z * se


def choose(rule: str, groups: dict) -> dict:
    """category -> chosen candidate (0, 1, 2) under ``rule`` for one run."""
    kind, *args = rule.split(":")
    nums = [float(a) for a in args]
    if kind == "margin":
        return {c: one_se_choice(e, fused=2, singles=[0, 1], margin=nums[0])[0] for c, (e, _) in groups.items()}
    if kind == "ref":
        d, m = nums
        out = {}
        for c, (e, _) in groups.items():
            ref = 1 if _beats(e, 1, 0, d) else 0
            out[c] = ref if not _beats(e, 2, ref, m) else 2
        return out
    if kind == "chance":
        z, m = nums
        out = {}
        for c, (e, _) in groups.items():
            informative = [k for k in (0, 1) if _informative(e[k], z)]
            if len(informative) == 1:
                out[c] = informative[0]
            else:
                out[c] = 2 if m == -math.inf else one_se_choice(e, fused=2, singles=[0, 1], margin=m)[0]
        return out
    every = torch.cat([e for e, _ in groups.values()], dim=1)
    if kind == "pooled":
        pick = one_se_choice(every, fused=2, singles=[0, 1], margin=nums[0])[0]
        return {c: pick for c in groups}
    if kind == "pooledref":
        ref = int(every[1].mean() < every[0].mean())
        return {c: (2 if _beats(e, 2, ref, nums[0]) else ref) for c, (e, _) in groups.items()}
    raise ValueError(f"unknown rule {rule!r}")


def score(rule: str, runs: list, n_boot: int) -> dict:
    """The rule's pooled differences to gsGB and MKL-F over one variant's runs."""
    acc, base, mklf, renders, cats, picks = [], [], [], [], [], [0, 0, 0]
    for seed, groups in runs:
        for c, k in choose(rule, groups).items():
            a = groups[c][1]
            acc.append(a[METHODS[k]])
            base.append(a["gsGB"])
            mklf.append(a["MKL-F"])
            renders += [seed] * len(a["gsGB"])
            cats += [c] * len(a["gsGB"])
            picks[k] += 1
    acc, base, mklf = (np.concatenate(x) for x in (acc, base, mklf))
    row = {"picks": picks}
    for name, ref in (("vs_gsgb", base), ("vs_mklf", mklf)):
        r = panel_bootstrap(acc, ref, renders, cats, n_boot=n_boot, seed=0)
        row[name] = [r["diff"], r["low"], r["high"]]
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("panel", type=Path)
    p.add_argument("--rules", default=",".join(
        [f"margin:{m}" for m in (-3, -2, -1.5, -1, -0.5, 0, 0.5, 1, 2)]
        + [f"ref:{d}:{m}" for d in (0, 1, 2, 3, "inf") for m in (-1, -0.5, 0, 0.5, 1)]
        + [f"chance:{z}:-inf" for z in (0, 1, 2, 3, 4)]
        + [f"pooled:{m}" for m in (-2, -1, 0, 1, 2)] + [f"pooledref:{m}" for m in (-2, -1, 0, 1)]),
        help="comma-separated rules (see above); the default is the grid of docs/results/v4-dev-rules.md")
    p.add_argument("--n-boot", type=int, default=500)
    p.add_argument("--out", type=Path, default=None, help="write OUT.md and OUT.json")
    a = p.parse_args(argv)
    data = load_traced(a.panel)
    variants = sorted(data, key=lambda v: (v != "default", v))
    table = {r: {v: score(r, data[v], a.n_boot) for v in variants} for r in a.rules.split(",")}
    head = "| rule | " + " | ".join(f"{v} ({len(data[v])})" for v in variants) + " | worst |"
    lines = [head, "|---" * (len(variants) + 2) + "|"]
    for r, row in table.items():
        cells = [f"{row[v]['vs_gsgb'][0]:+.2f} / {row[v]['vs_mklf'][0]:+.2f}" for v in variants]
        worst = min(row[v]["vs_gsgb"][0] for v in variants)
        lines.append(f"| {r} | " + " | ".join(cells) + f" | {worst:+.2f} |")
    md = "\n".join(lines) + "\n\n*Cell: rule − gsGB / rule − MKL-F, pooled mean accuracy difference (points).*\n"
    print(md)
    if a.out is not None:
        write_text(a.out.with_suffix(".md"), md)
        write_text(a.out.with_suffix(".json"), json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
