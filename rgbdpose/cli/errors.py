"""How a command ends: an error a user can fix becomes one line on stderr and an exit status."""

from __future__ import annotations

import sys
import warnings
from typing import Callable

__all__ = ["EXIT_USER_ERROR", "EXIT_OOM", "OOM_HINT", "run_command"]

EXIT_USER_ERROR = 2
EXIT_OOM = 3

OOM_HINT = (
    "out of memory: lower features.batch_size, embedding.n_neighbors or embedding.gb_dim, "
    "or run fewer categories per process (data.categories=[...] or torchrun)"
)


def _is_oom(e: BaseException) -> bool:
    """CUDA / CPU allocation failures: torch.OutOfMemoryError, MemoryError (numpy), allocator messages."""
    import torch

    if isinstance(e, (torch.OutOfMemoryError, MemoryError)):
        return True
    text = str(e).lower()
    return "out of memory" in text or "can't allocate memory" in text or "unable to allocate" in text


def _short_warning(message, category, filename, lineno, line=None) -> str:
    # One line per warning (no source line): dataset warnings name the file themselves.
    return f"warning: {message}\n"


def _where(e: BaseException) -> str:
    # Set by the sweep's job function: which run of the sweep raised the error.
    where = getattr(e, "rgbdpose_where", None)
    return f" [{where}]" if where else ""


def _report(e: Exception) -> int:
    """Print ``e`` as one line (and a hint how to see more); return its exit status."""
    from rgbdpose.config import ConfigError
    from rgbdpose.data import DatasetError
    from rgbdpose.errors import ExperimentError

    if _is_oom(e):
        detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"error: {OOM_HINT}{_where(e)}", file=sys.stderr)
        print(f"({type(e).__name__}: {detail[:300]}; run with --debug for the traceback)", file=sys.stderr)
        return EXIT_OOM
    if isinstance(e, (ConfigError, DatasetError, ExperimentError, ValueError, FileNotFoundError)):
        print(f"error: {e}{_where(e)}", file=sys.stderr)
        print("(run with --debug for the traceback)", file=sys.stderr)
        return EXIT_USER_ERROR
    print(f"error: unexpected {type(e).__name__}: {e}{_where(e)}", file=sys.stderr)
    print("(run with --debug for the traceback)", file=sys.stderr)
    return 1


def run_command(fn: Callable[[], None], debug: bool) -> int:
    """Call ``fn()``; turn an error into one line on stderr and an exit status.

    Returns:
        0 on success, 2 for an error the user can fix, 3 for out-of-memory, 130 for
        Ctrl-C and 1 for anything unexpected. With ``debug`` errors propagate (traceback).
    """
    saved_format = warnings.formatwarning
    if not debug:
        warnings.formatwarning = _short_warning
    try:
        fn()
        return 0
    except KeyboardInterrupt:
        if debug:
            raise
        print("interrupted: finished stages are cached; run the same command again to resume", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - the one place that turns errors into messages
        if debug:
            raise
        return _report(e)
    finally:
        warnings.formatwarning = saved_format
