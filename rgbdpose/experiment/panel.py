"""Run a panel of renders under a frozen protocol, then pool it: ``python -m rgbdpose.experiment.panel``.

A protocol (``configs/protocol/*.yaml``, docs/protocol.md) names the configuration, the render
variants with their development and confirmation seeds, the family of comparisons and the
analysis. This command runs ``train.py`` once per (variant, seed) of the chosen split into
``OUT/<variant>/seed-<seed>/`` (a finished run is kept and skipped, so an interrupted panel
resumes), each run a submitit job with one thread (:mod:`rgbdpose.experiment.launcher`:
``--jobs`` at a time on this machine, or a SLURM job array), then pools every variant's renders
(:func:`rgbdpose.report.panel.pool_panels`, Holm over the whole family) into ``OUT/panel.md``,
``panel.json`` and ``panel.png``::

    python -m rgbdpose.experiment.panel configs/protocol/panel-v1.yaml --split confirmation \\
        [--variants default,hard] [--out runs/panel-v1-confirmation] [--jobs 2] [--report-only] \\
        [--launcher local|slurm] [--time MIN] [--partition P] [--cpus N] [--mem-gb G]

Each run renders its own set (cached under ``data.cache_dir``), so a panel's cost is its renders
plus its runs; ``--jobs 2`` keeps both cores busy (one render or fit each).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rgbdpose.report.panel import SPLITS, load_protocol

from .launcher import LauncherSettings, Run, add_launcher_arguments, launch, launcher_settings

__all__ = ["load_protocol", "panel_jobs", "run_panel", "report_panel", "main"]  # load_protocol: report.panel's


def panel_jobs(proto: dict, split: str, variants: list[str] | None, out: Path) -> list[tuple[str, int, list[str], Path]]:
    """(variant, seed, train.py arguments, run folder) of every run of the split."""
    if split not in SPLITS:
        raise ValueError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    names = list(proto["variants"]) if not variants else variants
    unknown = [v for v in names if v not in proto["variants"]]
    if unknown:
        raise ValueError(f"--variants: {', '.join(unknown)} not in the protocol ({', '.join(proto['variants'])})")
    jobs = []
    for name in names:
        v = proto["variants"][name]
        for seed in v[split]:
            folder = out / name / f"seed-{seed}"
            args = ["--config", proto["config"], *proto.get("overrides", []), *v.get("overrides", []),
                    f"data.turntable.seed={seed}", f"out={folder}"]
            jobs.append((name, seed, args, folder))
    return jobs


def run_panel(proto: dict, split: str, out: Path, variants: list[str] | None = None,
              launcher: LauncherSettings | None = None) -> list[dict]:
    """Run every missing run of the split through the launcher; returns one record per run.

    A run whose folder holds ``metrics.json`` is kept (``seconds`` 0). A line is printed as each
    run ends; failed runs raise ``RuntimeError`` naming their logs, once the others have ended.
    """
    jobs = panel_jobs(proto, split, variants, out)
    done, todo, failed, t_start = [], {}, [], time.perf_counter()

    def record(name: str, seed: int, status: str, secs: float, code: int) -> None:
        print(f"[{len(done) + 1}/{len(jobs)}] {name} seed {seed}: {status} {secs:.0f} s "
              f"(panel {time.perf_counter() - t_start:.0f} s)", flush=True)
        done.append({"variant": name, "seed": seed, "seconds": secs, "code": code})

    for name, seed, args, folder in jobs:
        if (folder / "metrics.json").is_file():
            record(name, seed, "kept", 0.0, 0)
        else:
            todo[Run(f"{name} seed {seed}", tuple(args), folder.parent / f"seed-{seed}.log")] = (name, seed)
    for o in launch(list(todo), launcher or LauncherSettings(), out / ".submitit"):
        record(*todo[o.run], "ok" if o.code == 0 else f"FAILED ({o.error or f'exit {o.code}'})", o.seconds, o.code)
        if o.code != 0:
            failed.append(f"{o.run.label} (see {o.run.log})")
    if failed:
        raise RuntimeError("runs failed: " + ", ".join(failed))
    return done


def report_panel(proto: dict, split: str, out: Path, variants: list[str] | None = None) -> dict:
    """Pool the finished runs of the split per variant and write ``OUT/panel.{md,json,png}``."""
    from rgbdpose.report.compare import load_run
    from rgbdpose.report.panel import pool_panels, write_panel

    jobs = panel_jobs(proto, split, variants, out)
    runs, panels = [], {}
    for name, seed, _, folder in jobs:
        if not (folder / "metrics.json").is_file():
            raise FileNotFoundError(f"run {folder} has not finished (no metrics.json); run the panel first")
        panels.setdefault(name, []).append(len(runs))
        runs.append(load_run(folder))
    extra = {name: v["comparisons"] for name, v in proto["variants"].items() if v.get("comparisons")}
    a = proto["analysis"]
    pooled = pool_panels(runs, proto["comparisons"], n_boot=a["n_boot"], seed=a["seed"], level=a["level"],
                         fwer=a["alpha"], panels=panels, extra=extra)
    pooled.update(protocol=proto["name"], protocol_file=proto["path"], split=split)
    paths = write_panel(pooled, out)
    print(f"wrote {', '.join(map(str, paths))}")
    return pooled


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rgbdpose.experiment.panel", description=__doc__.split("\n\n")[0])
    ap.add_argument("protocol", help="a protocol file, e.g. configs/protocol/panel-v1.yaml")
    ap.add_argument("--split", default="development", choices=SPLITS,
                    help="development renders decide; confirmation renders only report")
    ap.add_argument("--variants", default=None, help="comma-separated variants of the protocol (default: all)")
    ap.add_argument("--out", default=None, help="default: runs/<protocol name>-<split>")
    ap.add_argument("--report-only", action="store_true", help="pool the finished runs without running any")
    add_launcher_arguments(ap)
    a = ap.parse_args(argv)
    try:
        launcher = launcher_settings(a)
        proto = load_protocol(a.protocol)
        variants = a.variants.split(",") if a.variants else None
        out = Path(a.out or f"runs/{proto['name']}-{a.split}")
        if not a.report_only:
            run_panel(proto, a.split, out, variants, launcher)
        from rgbdpose.report.panel import format_panel_markdown

        print(format_panel_markdown(report_panel(proto, a.split, out, variants)))
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: stopped; the finished runs are kept, the same command resumes the panel", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
