"""Where a panel's runs execute: submitit's executors, local on this machine, SLURM on a cluster.

A panel (:mod:`rgbdpose.experiment.panel`) hands each of its (variant, seed) runs to
:func:`launch` as a :class:`Run`: ``train.py``'s arguments and the log file its output goes to.
Each run is one submitit job, :func:`train_run` in the job's own process with one thread
(``OMP_NUM_THREADS=1``, exported by the job's setup, with :func:`bytecode_setup`'s lines):

* ``launcher="local"``: :class:`submitit.LocalExecutor`, ``jobs`` processes at a time on this
  machine (submitit starts every job it is given, so :func:`launch` submits the next run only
  when one finishes);
* ``launcher="slurm"``: :class:`submitit.SlurmExecutor`, every run in one job array of which
  SLURM runs ``jobs`` at a time, each task on ``cpus`` cores with ``mem_gb`` of memory in
  ``partition``, for at most ``time`` minutes.

submitit keeps its own files (the pickled call, the result, the job's stdout and stderr) in the
folder :func:`launch` is given; the panel uses ``OUT/.submitit/``, which on a cluster must be on
a file system the nodes share. A run that is stopped (the panel interrupted, the job killed or
out of time) leaves its run folder without ``metrics.json``: the panel runs it again, and
``train.py`` reuses the groups that run had finished.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import os
import signal
import sys
import time
import traceback
import typing
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

from rgbdpose.settings import SettingsError, choices, positive, positive_int, setting, validate

__all__ = ["LauncherSettings", "HELP", "Run", "Outcome", "add_launcher_arguments", "launcher_settings", "train_run", "launch",
           "bytecode_setup"]

#: What every job exports before its process starts: one thread for each run.
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: ``RGBDPOSE_BYTECODE=0`` leaves the jobs' bytecode settings as the caller's (scripts/pycache.sh's switch).
BYTECODE_SWITCH = "RGBDPOSE_BYTECODE"
#: Seconds between two looks at the running jobs.
POLL_S = 0.5


def _optional(check):
    return lambda v: None if v is None else check(v)


def flag(name: str) -> str:
    """The command-line option of a :class:`LauncherSettings` field."""
    return "--" + name.replace("_", "-")


@dataclass(frozen=True)
class LauncherSettings:
    """How a panel's runs are launched: the panel command's options of the same names (:data:`HELP`)."""

    launcher: Literal["local", "slurm"] = "local"
    jobs: int = setting(2, check=positive_int)
    time: int = setting(24 * 60, check=positive_int)
    partition: Optional[str] = None
    cpus: Optional[int] = setting(None, check=_optional(positive_int))
    mem_gb: Optional[float] = setting(None, check=_optional(positive))

    #: the fields that only SLURM reads
    SLURM_ONLY = ("partition", "cpus", "mem_gb")

    def __post_init__(self):
        validate(self, "", name=flag)
        if self.launcher == "local":
            given = [flag(f) for f in self.SLURM_ONLY if getattr(self, f) is not None]
            if given:
                raise SettingsError(f"{', '.join(given)}: SLURM options; add --launcher slurm, or leave them out")


#: What each :class:`LauncherSettings` field means (the command's ``--help``).
HELP = {
    "launcher": "local: submitit's local executor on this machine; slurm: a SLURM job array (submitit)",
    "jobs": "runs at a time, one thread each (slurm: the array's parallelism; default: %(default)s)",
    "time": "minutes a run may take; past them submitit stops it, a failed run that the next panel "
            "resumes (default: %(default)s)",
    "partition": "slurm: the partition (default: the cluster's)",
    "cpus": "slurm: cores of each run (default: 1; the run uses one thread)",
    "mem_gb": "slurm: memory of each run in GB (default: the cluster's)",
}


def add_launcher_arguments(parser) -> None:
    """Add one option per :class:`LauncherSettings` field to an argparse parser, typed as the field."""
    hints = typing.get_type_hints(LauncherSettings)
    for f in dataclasses.fields(LauncherSettings):
        if f.name == "launcher":
            extra = {"choices": choices(LauncherSettings, f.name)}
        else:
            kind = [t for t in typing.get_args(hints[f.name]) if t is not type(None)] or [hints[f.name]]
            extra = {"type": kind[0]}
        parser.add_argument(flag(f.name), dest=f.name, default=f.default, help=HELP[f.name], **extra)


def launcher_settings(args) -> LauncherSettings:
    """The settings from a namespace that :func:`add_launcher_arguments` parsed."""
    return LauncherSettings(**{f.name: getattr(args, f.name) for f in dataclasses.fields(LauncherSettings)})


@dataclass(frozen=True)
class Run:
    """One run: a label for the progress lines, ``train.py``'s arguments, its log file."""

    label: str
    args: tuple[str, ...]
    log: Path


@dataclass(frozen=True)
class Outcome:
    """How a run ended: ``code`` is train.py's exit status, -1 where the job itself failed (``error``)."""

    run: Run
    seconds: float
    code: int
    error: str | None = None


@contextlib.contextmanager
def _output_to(path: Path):
    """Point this process's stdout and stderr (file descriptors 1 and 2) at ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(path, "w") as fh:
        os.dup2(fh.fileno(), 1)
        os.dup2(fh.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, copy in zip((1, 2), saved):
                os.dup2(copy, fd)
                os.close(copy)


@contextlib.contextmanager
def _default_signals():
    """SIGTERM and SIGCONT back to their default actions, for the run.

    submitit's job process ignores both (it waits for its own timeout signal, SIGUSR2, which it
    keeps). The run's forked workers would inherit that, and a process pool could not stop them.
    """
    saved = {s: signal.signal(s, signal.SIG_DFL) for s in (signal.SIGTERM, signal.SIGCONT)}
    try:
        yield
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)


def train_run(args: Sequence[str], log: str | os.PathLike) -> int:
    """The job of a run: ``train.py ARGS`` in this process, its output into ``log``; its exit status.

    The train command is the CLI's, the layer above this one, so it is looked up by name (as a
    user would type it), not imported.
    """
    with _output_to(Path(log)), _default_signals():
        try:
            return int(importlib.import_module("rgbdpose.cli").train_main(list(args)) or 0)
        except SystemExit as e:
            return e.code if isinstance(e.code, int) else 1
        except Exception:  # noqa: BLE001 - the log holds the traceback, the panel names the log
            traceback.print_exc()
            return 1


def bytecode_setup(environ=os.environ, prefix: str | os.PathLike | None = None) -> list[str]:
    """Shell lines that let a job load cached bytecode, as ``scripts/pycache.sh`` does for ``train.py``.

    Every job is a new Python process. Where ``PYTHONDONTWRITEBYTECODE`` is set (as on this
    project's machines) and the package was installed without bytecode, each job compiled every
    module it imports, torch's and scipy's included: 12 s of a fresh default run's 347 s, measured
    with cProfile (``builtins.compile``, 2 665 modules). With ``PYTHONPYCACHEPREFIX`` the first job
    writes the bytecode under the environment's ``pycache/`` folder and the later ones read it;
    nothing is written beside the sources. Nothing is changed where the caller set a prefix of
    their own, where bytecode is written anyway, where ``RGBDPOSE_BYTECODE=0``, or where the
    folder cannot be written.

    Args:
        environ: the environment the jobs inherit.
        prefix: the bytecode folder (default ``<sys.prefix>/pycache``: the virtual environment's).
    """
    if environ.get(BYTECODE_SWITCH, "1") == "0" or environ.get("PYTHONPYCACHEPREFIX"):
        return []
    if not environ.get("PYTHONDONTWRITEBYTECODE"):
        return []
    folder = Path(prefix) if prefix is not None else Path(sys.prefix) / "pycache"
    parent = folder if folder.exists() else folder.parent
    if not os.access(parent, os.W_OK):
        return []
    return [f"export PYTHONPYCACHEPREFIX='{folder}'", "unset PYTHONDONTWRITEBYTECODE"]


def _executor(settings: LauncherSettings, folder: Path):
    import submitit

    setup = ["export " + " ".join(f"{k}={v}" for k, v in THREAD_ENV.items()), *bytecode_setup()]
    if settings.launcher == "local":
        ex = submitit.LocalExecutor(folder=folder)
        ex.update_parameters(timeout_min=settings.time, setup=setup)
        return ex
    try:
        ex = submitit.SlurmExecutor(folder=folder)
    except RuntimeError as e:  # no srun on PATH
        raise RuntimeError(f"--launcher slurm: {e} (run the panel where SLURM's commands are, a login node)") from e
    params = dict(job_name="rgbdpose-panel", time=settings.time, cpus_per_task=settings.cpus or 1,
                  array_parallelism=settings.jobs, setup=setup)
    if settings.partition:
        params["partition"] = settings.partition
    if settings.mem_gb:  # sbatch's --mem takes whole units: GB, or MB for a fraction of one
        gb = settings.mem_gb
        params["mem"] = f"{int(gb)}GB" if gb == int(gb) else f"{round(gb * 1024)}MB"
    ex.update_parameters(**params)
    return ex


def _outcome(job, run: Run, seconds: float) -> Outcome:
    try:
        return Outcome(run, seconds, int(job.result()))
    except Exception as e:  # noqa: BLE001 - submitit's errors: a killed job, a timeout, a lost result
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        return Outcome(run, seconds, -1, f"{type(e).__name__}: {first} (submitit's log {job.paths.stderr})")


def launch(runs: Sequence[Run], settings: LauncherSettings, folder: str | os.PathLike) -> Iterator[Outcome]:
    """Run every run through submitit; yields each :class:`Outcome` as its run ends.

    Locally at most ``settings.jobs`` runs are in flight; on SLURM all are submitted as one array.
    If the caller stops (an exception, ``KeyboardInterrupt``), the runs still in flight are cancelled.
    """
    ex = _executor(settings, Path(folder))
    queue, running = list(runs), {}
    try:
        if settings.launcher == "slurm" and queue:
            with ex.batch():
                jobs = [(ex.submit(train_run, r.args, str(r.log)), r) for r in queue]
            running = {job: (r, time.perf_counter()) for job, r in jobs}
            queue = []
        while queue or running:
            while queue and len(running) < settings.jobs:
                r = queue.pop(0)
                running[ex.submit(train_run, r.args, str(r.log))] = (r, time.perf_counter())
            for job in [j for j in running if j.done()]:
                r, t0 = running.pop(job)
                yield _outcome(job, r, time.perf_counter() - t0)
            if running:
                time.sleep(POLL_S)
    finally:
        for job in running:
            job.cancel(check=False)
