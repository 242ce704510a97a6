"""The README's fusion ablation table from the run folders of scripts/ablation_fusion.sh.

One row per run: mean pose accuracy per method, the kernel statistics that show a train/test
mismatch (mean off-diagonal G on training rows / test rows), each fused method's difference from
gsGB with its paired bootstrap 95 % interval (from metrics.json), and the test-video oracle.

    python scripts/fusion_table.py runs/ablation-fusion [ROW ...] [--json DEST]

With ``--json DEST`` the rows' metrics (methods, significance, oracle, chosen hyperparameters,
kernel statistics, protocol, run provenance) are also kept in one file, written atomically.
"""

import json
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rgbdpose.regression.registry import BASELINE, REGISTRY  # noqa: E402

#: Columns: the registry's methods on the image kernels (the CNN and nearest-pose baselines are
#: not in the fusion rows), those a row has, in registry order; the fused ones also get their
#: difference from the baseline.
METHODS = [m.key for m in REGISTRY if m.kernels and m.regressor.name != "nearest-pose"]
FUSED = [m.key for m in REGISTRY if m.kernels == ("rgb", "depth") and m.regressor.name != "nearest-pose"]


KEPT = ("methods", "significance", "oracle", "hyperparameters", "kernel_stats", "protocol", "run")


def write_json(root: Path, names: list[str], dest: Path) -> None:
    """The kept metrics of every finished row, as ``{row: {...}}``, written atomically to ``dest``."""
    rows = {}
    for name in names:
        path = root / name / "metrics.json"
        if path.is_file():
            m = json.loads(path.read_text())
            rows[name] = {k: m[k] for k in KEPT if k in m}
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.")
    with os.fdopen(fd, "w") as f:
        json.dump(rows, f, indent=1)
    os.replace(tmp, dest)


def main() -> None:
    args = sys.argv[1:]
    dest = None
    if "--json" in args:
        i = args.index("--json")
        if i + 1 >= len(args):
            sys.exit("--json needs a destination file")
        dest = Path(args[i + 1])
        del args[i : i + 2]
    if not args:
        sys.exit(__doc__)
    root = Path(args[0])
    names = args[1:] or sorted(p.parent.name for p in root.glob("*/metrics.json"))
    runs = [json.loads((root / n / "metrics.json").read_text()) for n in names if (root / n / "metrics.json").is_file()]
    methods = [k for k in METHODS if any(k in m["methods"] for m in runs)]
    fused = [k for k in FUSED if any(k in (m.get("significance") or {}) for m in runs)]
    head = ["row", *methods, "G train/test", *[f"{m} − {BASELINE} [95%]" for m in fused], "oracle"]
    print("| " + " | ".join(head) + " |")
    print("| " + " | ".join(["---"] + ["---:"] * (len(head) - 1)) + " |")
    for name in names:
        path = root / name / "metrics.json"
        if not path.is_file():
            print(f"| {name} | " + " | ".join(["not run"] + [""] * (len(head) - 2)) + " |")
            continue
        m = json.loads(path.read_text())
        cells = [name] + [f"{m['methods'][k]['mean']:.2f}" if k in m["methods"] else "" for k in methods]
        ks = m.get("kernel_stats") or {}
        if ks:
            g = sum(v["G"]["mean"] for v in ks.values()) / len(ks)
            gt = sum(v["G_test"]["mean"] for v in ks.values()) / len(ks)
            cells.append(f"{g:.2f} / {gt:.2f}")
        else:
            cells.append("")
        sig = m.get("significance") or {}
        for k in fused:
            d = sig.get(k)
            star = "*" if d and (d["low"] > 0 or d["high"] < 0) else ""
            cells.append(f"{d['diff']:+.2f} [{d['low']:+.2f}, {d['high']:+.2f}]{star}" if d else "")
        o = m.get("oracle")
        cells.append(f"{o['mean']:.2f}" if o else "")
        print("| " + " | ".join(cells) + " |")
    if dest is not None:
        write_json(root, names, dest)


if __name__ == "__main__":
    main()
