"""Development tool for mkl-gated-shift (issue 35): per-category held-out curves over η, and rules on them.

Two steps, both on a finished panel folder (``OUT/<variant>/seed-<s>/``, seen renders only):

``collect`` reruns each run (its own ``config.yaml``, caches warm) with ``methods=[gsgb,mkl-f,mkl-learned]``
(mkl-learned only so that the held-out folds are refitted and embedded like the test video; with
single-kernel and closed-form methods alone the fit slices the in-sample kernels instead) and, for every
category, writes ``DATA/<variant>-<seed>/<category>.npz``: a 101-point grid of η_rgb, the held-out
angular error of every training image at each η (the folds' predictions at the configured λ), the
test predictions at each η and the true test poses::

    python scripts/shift_offline.py collect runs/panel-v6-confirmation --data /tmp/curves-v6 --work /tmp/curves-v6-runs

``rules`` composes, per category, a choice of η from those curves with the panel's own MKL-F and
MKL-gated weights (``metrics.json``) and prints, per variant, the mean over renders of the rule's test
accuracy minus gsGB's and minus MKL-F's, and how often the rule moved η::

    python scripts/shift_offline.py rules runs/panel-v6-confirmation --data /tmp/curves-v6 --thresholds 3 4 5

The rule is mkl-gated-shift's (rgbdpose.regression.weighting.weightings.ShiftWeighting): the gate's
single kernel where it closes, else η_F, moved to the grid's least-error η* when η* > η_F and the mean
held-out error falls by more than the threshold (degrees); ``--both-sides`` also allows moves towards
the depth kernel when it is the better single kernel on held-out data. Offline the errors at η_F are
the nearest grid point's (the method computes them at η_F itself).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GRID = np.linspace(0.0, 1.0, 101)


def _collector(data_dir: str) -> None:
    """Inside a training process: wrap the fixed-η sweep so that it also writes the curves."""
    import torch

    from rgbdpose.experiment import fitting
    from rgbdpose.regression import angles_to_targets, targets_to_angles
    from rgbdpose.regression.heldout.schemes import heldout_scheme
    from rgbdpose.regression.kernel_sum import combine_kernels
    from rgbdpose.regression.ridge.estimators import KernelRidge

    original = fitting.eta_sweep

    def sweep(kernels, train, test, eta_grid, settings, *, seed=0, folds=None, heldout=False):
        out = original(kernels, train, test, eta_grid, settings, seed=seed, folds=folds, heldout=heldout)
        V = angles_to_targets(train.poses.double()).to(kernels.device)
        scheme = heldout_scheme(settings.heldout, train.videos, settings.cv, seed, train.poses, settings.yaw_arcs)
        held = scheme.data(kernels, folds).at(None, None)
        true = train.poses.double().cpu().numpy()
        K, G = kernels.train()
        Kt, Gt = kernels.test(test)
        curves = {}
        # "fused": w = (e, 1 - e); "masked": w = (e, 0), the visual kernel alone at λ / e (e > 0)
        for kind, weights in (("", lambda e: (e, 1.0 - e)), ("m", lambda e: (max(e, 1e-3), 0.0))):
            errors, preds = [], []
            for e in GRID:
                w = torch.tensor(weights(e), dtype=torch.float64, device=K.device)
                ang = targets_to_angles(held.path(w, V, [settings.alpha])[0]).cpu().numpy()
                d = np.abs((ang - true + 180.0) % 360.0 - 180.0)
                errors.append(d.astype(np.float32))
                reg = KernelRidge(alpha=settings.alpha).fit(combine_kernels([K, G], w), V)
                preds.append(targets_to_angles(reg.predict(combine_kernels([Kt, Gt], w))).cpu().numpy())
            curves[kind + "eimg"], curves[kind + "tpred"] = np.array(errors), np.array(preds)
        os.makedirs(data_dir, exist_ok=True)
        np.savez(Path(data_dir) / f"{test.categories[0]}.npz", grid=GRID, ttrue=test.poses.double().cpu().numpy(),
                 **curves)
        return out

    fitting.eta_sweep = sweep


def collect(panel: Path, data: Path, work: Path) -> None:
    runs = sorted(p for p in panel.glob("*/seed-*") if (p / "config.yaml").exists())
    if not runs:
        raise SystemExit(f"{panel}: no run folders (<variant>/seed-<s>/config.yaml)")
    for i, run in enumerate(runs, 1):
        name = f"{run.parent.name}-{run.name.split('-', 1)[1]}"
        if (work / name / "metrics.json").exists():
            continue
        print(f"[{i}/{len(runs)}] {name}", flush=True)
        code = ("import sys; sys.path.insert(0, %r); import shift_offline as s; s._collector(%r); "
                "from rgbdpose.cli import train_main; sys.argv = ['train.py'] + sys.argv[1:]; sys.exit(train_main())"
                % (str(ROOT / "scripts"), str(data / name)))
        subprocess.run([sys.executable, "-c", code, "--config", str(run / "config.yaml"), f"out={work / name}",
                        "methods=[gsgb,mkl-f,mkl-learned]", "report.weight_sweep_points=11",
                        "report.tensorboard=false"], check=True, cwd=ROOT,
                       env=dict(os.environ, OMP_NUM_THREADS="1"), stdout=subprocess.DEVNULL)


def _accuracy(pred, true) -> float:
    from rgbdpose.evaluation.metrics import pose_accuracy

    a = float(np.mean(pose_accuracy(pred, true)))
    return 100.0 * a if a <= 1.0 else a


def choose(c: dict, threshold: float, both_sides: bool = False, chance_margin: float | None = None) -> float:
    if c["gate"] is not None:
        from rgbdpose.regression.weighting.weightings import CHANCE_ERROR_DEG

        kept = c["eimg"][int(round(c["gate"] * (len(GRID) - 1)))].astype(np.float64).mean()
        if chance_margin is None or kept < CHANCE_ERROR_DEG - chance_margin:
            return c["gate"]
        # mkl-checked-shift: the kept kernel is at chance on held-out data, the closure is set aside
    e = c["eimg"].astype(np.float64)
    mean = e.mean(1)
    i_f = int(np.argmin(np.abs(GRID - c["eta_f"])))
    i = int(np.argmin(mean))
    end = (1.0 if mean[-1] <= mean[0] else 0.0) if both_sides else 1.0
    towards = (GRID[i] - c["eta_f"]) * (end - c["eta_f"]) > 0
    return float(GRID[i]) if towards and mean[i_f] - mean[i] > threshold else c["eta_f"]


def rules(panel: Path, data: Path, thresholds: list[float], both_sides: bool,
          chance_margin: float | None = None) -> None:
    by_variant = defaultdict(dict)
    for d in sorted(data.glob("*")):
        variant, seed = d.name.rsplit("-", 1)
        metrics = json.loads((panel / variant / f"seed-{seed}" / "metrics.json").read_text())
        w = metrics["weights"]
        cats = []
        for f in sorted(d.glob("*.npz")):
            z = np.load(f)
            g = f.stem
            gw = w["MKL-gated"][g]
            cats.append(dict(eimg=z["eimg"], acc=np.array([_accuracy(p, z["ttrue"]) for p in z["tpred"]]),
                             eta_f=w["MKL-F"][g]["rgb"],
                             gate=None if (gw["rgb"] > 0 and gw["depth"] > 0) else gw["rgb"]))
        by_variant[variant][seed] = cats
    print(f"{panel}: rule - gsGB / rule - MKL-F (share of categories moved); [MKL-F - gsGB]")
    for variant, seeds in by_variant.items():
        line = f"  {variant:17s} renders {len(seeds)}"
        gs = [np.mean([np.interp(1.0, GRID, c["acc"]) for c in cats]) for cats in seeds.values()]
        fs = [np.mean([np.interp(c["eta_f"], GRID, c["acc"]) for c in cats]) for cats in seeds.values()]
        line += f" [{np.mean(np.subtract(fs, gs)):+.2f}]"
        for t in thresholds:
            rs = [np.mean([np.interp(choose(c, t, both_sides, chance_margin), GRID, c["acc"]) for c in cats])
                  for cats in seeds.values()]
            moved = np.mean([choose(c, t, both_sides, chance_margin) != (c["gate"] if c["gate"] is not None else c["eta_f"])
                             for cats in seeds.values() for c in cats])
            line += f" | {t:g}: {np.mean(np.subtract(rs, gs)):+.2f} / {np.mean(np.subtract(rs, fs)):+.3f} ({moved:.2f})"
        print(line)


def closures(panel: Path, data: Path) -> None:
    """Every category where the gate kept one kernel: the kept kernel's mean held-out error, the
    test accuracy of the closure, of MKL-F and of the visual kernel alone at λ/η_F (does MKL-F's
    gain there come from the kernel sum's smaller scale, i.e. a larger effective λ?)."""
    kept_errors = defaultdict(list)
    print("variant seed category: kept held-out error | test: closure, MKL-F, visual at λ/η_F")
    for d in sorted(data.glob("*")):
        variant, seed = d.name.rsplit("-", 1)
        w = json.loads((panel / variant / f"seed-{seed}" / "metrics.json").read_text())["weights"]
        for f in sorted(d.glob("*.npz")):
            gw = w["MKL-gated"][f.stem]
            if gw["rgb"] > 0 and gw["depth"] > 0:
                continue
            z = np.load(f)
            k = int(round(gw["rgb"] * (len(GRID) - 1)))
            eta_f = w["MKL-F"][f.stem]["rgb"]
            acc = np.array([_accuracy(p, z["ttrue"]) for p in z["tpred"]])
            macc = np.array([_accuracy(p, z["ttrue"]) for p in z["mtpred"]]) if "mtpred" in z else None
            kept = float(z["eimg"][k].astype(np.float64).mean())
            kept_errors[f.stem == "ball"].append(kept)
            masked = f"{np.interp(eta_f, GRID, macc):6.2f}" if macc is not None else "     -"
            print(f"  {variant} {seed} {f.stem:13s}: {kept:5.1f} | {acc[k]:6.2f} {np.interp(eta_f, GRID, acc):6.2f} {masked}")
    for is_ball, errs in kept_errors.items():
        e = np.array(errs)
        print(f"{'ball' if is_ball else 'other categories'}: {len(e)} closures, kept held-out error "
              f"{e.mean():.1f} ± {e.std(ddof=1) if len(e) > 1 else 0:.1f} (min {e.min():.1f}, max {e.max():.1f})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="step", required=True)
    c = sub.add_parser("collect")
    c.add_argument("panel", type=Path)
    c.add_argument("--data", type=Path, required=True)
    c.add_argument("--work", type=Path, required=True)
    r = sub.add_parser("rules")
    r.add_argument("panel", type=Path)
    r.add_argument("--data", type=Path, required=True)
    r.add_argument("--thresholds", type=float, nargs="+", default=[3.0, 4.0, 5.0])
    r.add_argument("--both-sides", action="store_true")
    r.add_argument("--chance-margin", type=float, default=None,
                   help="mkl-checked-shift's rule: a closure stands only if the kept kernel's mean held-out "
                        "error is below 90 minus this (degrees)")
    m = sub.add_parser("closures", help="every gate closure: the kept kernel's held-out error, the test cost "
                                        "against MKL-F, and the visual kernel alone at λ/η_F (the masked curve)")
    m.add_argument("panel", type=Path)
    m.add_argument("--data", type=Path, required=True)
    a = ap.parse_args(argv)
    if a.step == "collect":
        collect(a.panel, a.data, a.work)
    elif a.step == "rules":
        rules(a.panel, a.data, a.thresholds, a.both_sides, a.chance_margin)
    elif a.step == "closures":
        closures(a.panel, a.data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
