"""The run's environment: the device, the code's commit, per-group seeds and stage timing."""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
import time
from pathlib import Path

import torch

from rgbdpose.config import ConfigError
from rgbdpose.profiling import StageClock

__all__ = ["resolve_device", "git_commit", "group_seed", "machine_info", "available_cpus", "resolve_threads",
           "apply_threads", "Timer"]


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA when torch sees a device, else the CPU; ``cuda`` without one is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda was asked for, but torch sees no CUDA device; use device=cpu or auto")
    return torch.device(name)


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity mask), else ``os.cpu_count()``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no sched_getaffinity (macOS, Windows)
        return max(1, os.cpu_count() or 1)


def resolve_threads(value, local_world: int = 1) -> int | None:
    """The thread count of the ``threads`` setting: None for null (torch's choice), the CPUs
    of the affinity mask shared among the ``local_world`` processes of this node for
    ``"auto"``, else the number itself.

    Example:
        >>> resolve_threads(None), resolve_threads(3)
        (None, 3)
        >>> resolve_threads("auto") == available_cpus()
        True
    """
    if value is None:
        return None
    if value == "auto":
        return max(1, available_cpus() // max(1, local_world))
    if isinstance(value, int) and not isinstance(value, bool) and value > 0:
        return value
    raise ConfigError(f"threads must be null, 'auto' or a positive integer, got {value!r}")


def apply_threads(value, local_world: int = 1) -> int:
    """Set torch's CPU threads from the ``threads`` setting (once, at run start); returns the
    intra-op thread count now in force.

    The inter-op pool is set too where torch still allows it (only before its first parallel
    work, and only once per process); otherwise it is left as it is.
    """
    n = resolve_threads(value, local_world)
    if n is not None:
        torch.set_num_threads(n)
        try:
            torch.set_num_interop_threads(n)
        except RuntimeError:  # already set, or inter-op work has started: keep it
            pass
    return torch.get_num_threads()


def git_commit() -> str:
    """The short commit of the package's checkout, or ``unknown`` outside git."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() or "unknown"
    except Exception:
        return "unknown"


def group_seed(seed: int, group: str) -> int:
    """A per-group seed, so that a group's result does not depend on which process or in
    which order it is fitted (single-process and torchrun runs give the same numbers).

    Example:
        >>> group_seed(0, "cup") == group_seed(0, "cup") != group_seed(1, "cup")
        True
    """
    h = int.from_bytes(hashlib.sha256(f"{seed}:{group}".encode()).digest()[:4], "little")
    return h % (2**31 - 1)


def machine_info(commit: str, device: torch.device, processes: int, threads: int | None = None) -> dict:
    """The ``run`` block of ``metrics.json``: where and when the numbers were made (``threads``:
    torch's intra-op threads per process)."""
    return {
        "commit": commit,
        "device": str(device),
        "processes": processes,
        "threads": torch.get_num_threads() if threads is None else threads,
        "machine": platform.machine(),
        "date": time.strftime("%Y-%m-%d"),
    }


#: The run's timing table: ``with timer("fit"):`` opens the named range ``fit``, and the
#: package's own ranges inside it (graph, eigensolver, ridge_solve, ...) are timed too
#: (see :mod:`rgbdpose.profiling`).
Timer = StageClock
