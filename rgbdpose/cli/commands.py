"""The two commands: ``train.py`` / ``rgbdpose-train`` and ``eval.py`` / ``rgbdpose-eval``.

Each parses its arguments, composes the config (:mod:`.compose`) and hands the job to Hydra,
whose job function calls :mod:`rgbdpose.experiment`; :func:`.errors.run_command` turns errors
into one line and an exit status.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from .compose import (
    DEFAULT_CONFIG, SWEEP_ENV, compose_all, config_file, file_content, hydra_args, job_config, job_dir,
    job_sweep, launch, parse_overrides, register, sweep_info, sweep_jobs, sweep_subdir,
)
from .errors import run_command

__all__ = ["train_main", "eval_main"]

_EPILOG = """\
overrides use Hydra's grammar: key=value, lists as key=[a,b]; quote values that hold spaces,
commas or brackets (key='a b'). With -m, key=a,b sweeps over a and b (also range(0,3),
choice(a,b)); hydra/launcher=joblib runs the sweep in parallel, hydra.* keys set Hydra.
See docs/usage.md."""


def _parser(prog: str, description: str, eval_mode: bool) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=Path(sys.argv[0]).name or prog, description=description, epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    if eval_mode:
        p.add_argument("--run", required=True, help="a finished run folder (holds config.yaml and models/)")
        p.add_argument("--config", default=None, help="config file (default: the run's config.yaml)")
    else:
        p.add_argument("--config", default=None, metavar="FILE",
                       help=f"YAML config file (default: configs/{DEFAULT_CONFIG.name})")
        p.add_argument("--config-name", "-cn", default=None, metavar="NAME",
                       help="Hydra's spelling: the config NAME[.yaml] in --config-path, e.g. ablation/heldout_loo")
        p.add_argument("--config-path", "--config-dir", "-cp", "-cd", dest="config_path", default=None,
                       metavar="DIR", help="folder of --config-name (default: configs/)")
        p.add_argument("--multirun", "-m", action="store_true",
                       help="sweep: one run per combination of comma-separated override values")
    p.add_argument("--cfg", choices=("job", "hydra", "all"), default=None,
                   help="print the composed config (job: ours, hydra: Hydra's) and exit")
    p.add_argument("--resolve", action="store_true", help="with --cfg: resolve interpolations")
    p.add_argument("--debug", action="store_true", help="show Python tracebacks on errors")
    p.add_argument("overrides", nargs="*", help="key=value overrides, e.g. methods=[mkl-f] seed=1")
    return p


def _train_job(cfg) -> None:
    """Hydra's task for train.py: one run (of a sweep) in the folder Hydra made for it."""
    # Worker processes of a launcher start with logging unconfigured.
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    import rgbdpose.experiment as experiment

    label = ""
    try:
        cfg, label = job_config(cfg)
        sweep = job_sweep()
        if sweep:
            experiment.run_training(cfg, sweep=sweep)
        else:
            experiment.run_training(cfg)
    except Exception as e:
        if label:  # the sweep goes on; run_command names this run in its report
            e.rgbdpose_where = label
            print(f"{label} failed: {type(e).__name__}: {e}", file=sys.stderr)
        raise


def train_main(argv: list[str] | None = None) -> int:
    args = _parser("train.py", "Fit and evaluate pose regressors (the paper's Table 1).", False).parse_intermixed_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    def go():
        from rgbdpose.config import ConfigError, check_override, default_run_dir

        for item in args.overrides:
            check_override(item)
        content = file_content(config_file(args))
        jobs, swept = sweep_jobs(args.overrides, args.multirun)
        rank, world = int(os.environ.get("RANK", "0")), int(os.environ.get("WORLD_SIZE", "1"))
        if args.multirun and world > 1:
            raise ConfigError("-m cannot run under torchrun: sweep with train.py -m, each job in one process")
        register(content, {})
        first, _ = compose_all(jobs[:1], swept, args.multirun)  # out= of the run (the sweep's parent)
        base = str(first[0].out) if first[0].out is not None else str(default_run_dir())
        if rank > 0:
            # Under torchrun rank 0 names the run folder (its clock may be a second apart)
            # and writes Hydra's record; the other ranks write nothing.
            register(content, {"job": {"name": "train", "chdir": False}, "run": {"dir": "."}, "output_subdir": None})
            launch(_train_job, hydra_args(args, args.overrides))
            return
        settings = {
            # Settings of where the data is and where the runs go stay out of
            # ${hydra.job.override_dirname}, for readable sweep folder names (docs/usage.md).
            "job": {"name": "train", "chdir": False,
                    "config": {"override_dirname": {"exclude_keys": ["out", "data.root", "data.cache_dir"]}}},
            "run": {"dir": base},
            # each run folder is named by its swept overrides (kernels.normalize=none)
            "sweep": {"dir": base, "subdir": sweep_subdir(jobs, swept) if args.multirun else "${hydra.job.num}"},
            "output_subdir": ".hydra",
        }
        register(content, settings)
        configs, hydra_cfg = compose_all(jobs, swept, args.multirun)  # every job, before any work
        if args.multirun:  # every run logs the sweep's columns: its swept keys, the methods of any job
            settings["job"]["env_set"] = {SWEEP_ENV: json.dumps(sweep_info(configs, swept))}
            register(content, settings)
        launch(_train_job, hydra_args(args, args.overrides))
        if args.multirun and not args.cfg:
            try:  # hydra.sweep.dir=... on the command line moves the sweep
                base = str(hydra_cfg.sweep.dir)
            except Exception:  # noqa: BLE001 - an interpolation only Hydra's job can resolve
                pass
            print(
                f"sweep: {len(jobs)} runs in {base}/ (swept: {', '.join(swept) or 'nothing'}); "
                f"tensorboard --logdir {base}; python -m rgbdpose.report.compare {base}"
            )

    return run_command(go, args.debug)


def _eval_job(cfg) -> None:
    """Hydra's task for eval.py: re-evaluate the run folder (Hydra's run dir)."""
    import rgbdpose.experiment as experiment

    from rgbdpose.config import finalize_config, settings

    run, _ = job_dir()
    experiment.run_evaluation(Path(run), settings(finalize_config(cfg)))


def eval_main(argv: list[str] | None = None) -> int:
    args = _parser("eval.py", "Re-evaluate a finished run from its saved models, into RUN/eval/videos-<v>/.",
                   True).parse_intermixed_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    def go():
        from rgbdpose.config import ConfigError, check_override

        for item in args.overrides:
            check_override(item)
        run = Path(args.run)
        path = Path(args.config) if args.config else run / "config.yaml"
        if not path.is_file():
            raise ConfigError(f"{path} not found: --run must name a finished run folder")
        content = file_content(path)
        register(content, {})
        if any(ov.is_sweep_override() for ov in parse_overrides(args.overrides)):
            raise ConfigError("eval.py re-evaluates one run: give one value per key (sweeps are train.py -m)")
        jobs, _ = sweep_jobs(args.overrides, False)
        compose_all(jobs, [], False)
        # Hydra writes nothing into the run folder (no .hydra/): eval only rewrites the results.
        register(content, {"job": {"name": "eval", "chdir": False}, "run": {"dir": str(run)}, "output_subdir": None})
        launch(_eval_job, hydra_args(args, args.overrides))

    return run_command(go, args.debug)
