"""Run train.py and keep what ``mkl-select`` saw: each category's held-out error per image of its three
candidates (the visual kernel alone, the depth kernel alone, the F-measure fusion).

A development tool for rules over weightings (issue 35): the run itself is an ordinary train.py run;
beside its ``metrics.json`` this writes ``select_trace.json`` (atomically), one record a category::

    {"category": ..., "fused_weights": [η_rgb, η_depth], "errors": [[...], [...], [...]]}

(rows: gsGB, dHOG, fused; one column per held-out training image, degrees). The category is found
by the fused weights, which are MKL-F's (``metrics.json``'s ``weights``). With λ fixed, each
candidate's test predictions are those of gsgb, dhog and mkl-f in the same run, so
``scripts/select_rules.py`` can score any rule over the three on the test videos exactly::

    python scripts/select_trace.py --config configs/default.yaml methods=[dhog,gsgb,mkl-f,mkl-select] out=runs/x
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rgbdpose.atomic import write_text
from rgbdpose.cli import train_main
from rgbdpose.regression.weighting import weightings
from rgbdpose.regression.weighting.weightings import SelectWeighting


def _category_of(fused: list[float], mklf: dict) -> str:
    """The category whose MKL-F weights are ``fused`` (to 1e-9)."""
    hits = [c for c, w in mklf.items() if abs(w["rgb"] - fused[0]) < 1e-9 and abs(w["depth"] - fused[1]) < 1e-9]
    if len(hits) != 1:
        raise RuntimeError(f"fused weights {fused} match {len(hits)} categories' MKL-F weights, expected one")
    return hits[0]


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    outs = [a.split("=", 1)[1] for a in argv if a.startswith("out=")]
    if not outs:
        raise SystemExit("select_trace.py: give the run folder as out=DIR (the trace is written beside metrics.json)")
    if not any(a.startswith("methods=") and "mkl-f" in a and "mkl-select" in a for a in argv):
        raise SystemExit("select_trace.py: methods= must include mkl-f and mkl-select")
    records = []
    original = SelectWeighting.choose

    def traced(self, held, V, alpha, settings=None):
        w, info = original(self, held, V, alpha, settings)
        records.append({"fused_weights": info["fused_weights"], "errors": info["errors"].tolist()})
        return w, info

    weightings.SelectWeighting.choose = traced
    try:
        code = train_main(argv)
    finally:
        weightings.SelectWeighting.choose = original
    if code != 0:
        return code
    run = Path(outs[-1])
    mklf = json.loads((run / "metrics.json").read_text())["weights"]["MKL-F"]
    for r in records:
        r["category"] = _category_of(r["fused_weights"], mklf)
    if sorted(r["category"] for r in records) != sorted(mklf):
        raise RuntimeError(f"traced {len(records)} selections for {len(mklf)} categories")
    write_text(run / "select_trace.json", json.dumps(records))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
