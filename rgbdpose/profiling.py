"""Named stage ranges: one name in the profiler trace, the run's timing table and the benchmarks.

Every stage of the package runs inside ``with stage("graph"):``. That one call

* opens a ``torch.profiler.record_function("graph")`` range, so the stage is a named span of a
  ``torch.profiler`` trace (TensorBoard's profiler plugin, Perfetto, ``chrome://tracing``), and
* adds the stage's wall time and CPU time (this process's, plus that of the child processes it
  waited for inside the range, e.g. the renderer's workers), under the same name, to every
  :class:`StageClock` listening at the time: the run's timing tables (``metrics.json``'s
  ``timing_s`` and ``timing_cpu_s``) and the benchmarks' per-stage tables
  (``benchmarks/protocol_scale.py``, ``benchmarks/panel.py``).

So nothing has to replace a package function to time it, and a range that moves with its
code keeps its name. With no clock listening and no profiler running a range costs a few
microseconds, so ranges sit around whole stages, never inside per-image loops.

Ranges nest (``embedding`` holds ``graph``, which holds ``knn``). A name's seconds include its
inner ranges, so a clock's rows do not add up to the total. A name entered again inside itself
(the recursion of a fallback) is timed once, by the outer range.

The package's ranges (:data:`STAGES`) are listed in ``docs/architecture.md``.
"""

from __future__ import annotations

import os
import threading
import time
from collections import defaultdict
from contextlib import contextmanager, nullcontext
from pathlib import Path

import torch

__all__ = ["STAGES", "StageClock", "cpu_seconds", "profile_trace", "stage"]

#: The named ranges the package opens, in pipeline order (the docs and the benchmarks read
#: this list; a new range is added here).
STAGES = (
    "keypoints", "local_descriptor", "dhog",  # features
    "graph", "knn", "eigensolver", "global_embedding", "out_of_sample",  # embedding
    "set_kernel", "rbf_kernel",  # kernels
    "kernel_weights", "ridge_solve",  # weighting and regression
)  # fmt: skip


class _State(threading.local):
    def __init__(self):
        self.clocks: list[StageClock] = []  # listening now
        self.open: list[str] = []  # names of the ranges open now, outermost first


_state = _State()


def cpu_seconds() -> float:
    """CPU seconds used so far: this process's (every thread) and its waited-for children's."""
    t = os.times()
    return time.process_time() + t.children_user + t.children_system


@contextmanager
def stage(name: str):
    """A named range: a profiler span and, for every listening :class:`StageClock`, wall time.

    Args:
        name: the range's name (see :data:`STAGES` for the package's own).

    Example:
        >>> with StageClock() as clock:
        ...     with stage("graph"):
        ...         pass
        >>> list(clock.seconds)
        ['graph']
    """
    st = _state
    with torch.profiler.record_function(name):
        if not st.clocks or name in st.open:
            yield
            return
        clocks = list(st.clocks)
        for c in clocks:
            c._enter(name)
        st.open.append(name)
        t0, c0 = time.perf_counter(), cpu_seconds()
        try:
            yield
        finally:
            for c in clocks:
                c.sync()
            dt, dc = time.perf_counter() - t0, cpu_seconds() - c0
            st.open.pop()
            for c in clocks:
                c._exit(name, dt, dc)


class StageClock:
    """Wall seconds, CPU seconds and call counts per range name, of every :func:`stage` range it hears.

    A clock listens inside ``with clock:`` and inside each of its own ranges, ``with
    clock("fit"):``, which opens the range ``fit`` (so the ranges that the package opens
    within it are timed as well).

    Args:
        only: record just these names (None: every range heard).
        cuda_sync: synchronise CUDA before a range's clock stops, so asynchronous kernels are
            counted in the range that launched them.

    Attributes:
        seconds: ``{name: wall seconds}``, accumulated over calls.
        cpu_seconds: ``{name: CPU seconds}`` (:func:`cpu_seconds`: above the wall time when several
            threads or child processes worked, below it when the process waited).
        calls: ``{name: number of ranges}``.
    """

    def __init__(self, only=None, cuda_sync: bool = False):
        self.only = None if only is None else frozenset(only)
        self.cuda_sync = bool(cuda_sync)
        self.seconds: dict[str, float] = defaultdict(float)
        self.cpu_seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._depth = 0

    # listening -----------------------------------------------------------------------
    def __enter__(self) -> "StageClock":
        if self._depth == 0:
            _state.clocks.append(self)
        self._depth += 1
        return self

    def __exit__(self, *exc) -> None:
        self._depth -= 1
        if self._depth == 0:
            _state.clocks.remove(self)

    @contextmanager
    def __call__(self, name: str):
        """Open the range ``name`` and listen inside it."""
        with self, stage(name):
            yield

    # hooks (a subclass may measure more, e.g. memory) --------------------------------
    def wants(self, name: str) -> bool:
        return self.only is None or name in self.only

    def sync(self) -> None:
        if self.cuda_sync and torch.cuda.is_available():
            torch.cuda.synchronize()

    def _enter(self, name: str) -> None:
        if self.wants(name):
            self.sync()
            self.on_enter(name)

    def _exit(self, name: str, seconds: float, cpu: float = 0.0) -> None:
        if self.wants(name):
            self.seconds[name] += seconds
            self.cpu_seconds[name] += cpu
            self.calls[name] += 1
            self.on_exit(name, seconds)

    def on_enter(self, name: str) -> None:
        """Called as a recorded range opens (before its clock starts)."""

    def on_exit(self, name: str, seconds: float) -> None:
        """Called as a recorded range closes."""


def profile_trace(trace_dir: str | Path | None, worker: str | None = None):
    """A ``torch.profiler.profile`` that writes its trace for TensorBoard into ``trace_dir``.

    The trace (``<worker>.<time>.pt.trace.json``, written by
    ``torch.profiler.tensorboard_trace_handler``; the worker name defaults to
    ``<host>_<pid>``) holds every op, grouped under the named ranges. Open it with the
    profiler plugin (``pip install torch-tb-profiler``, then ``tensorboard --logdir
    <trace_dir>``, tab PYTORCH_PROFILER) or load the JSON in Perfetto or ``chrome://tracing``.

    Args:
        trace_dir: the folder; None profiles nothing (a no-op context).
        worker: the trace's name in TensorBoard's worker list (e.g. the category).
    """
    if trace_dir is None:
        return nullcontext()
    acts = [torch.profiler.ProfilerActivity.CPU]
    if torch.cuda.is_available():
        acts.append(torch.profiler.ProfilerActivity.CUDA)
    Path(trace_dir).mkdir(parents=True, exist_ok=True)
    handler = torch.profiler.tensorboard_trace_handler(str(trace_dir), worker_name=worker)
    return torch.profiler.profile(activities=acts, on_trace_ready=handler)
