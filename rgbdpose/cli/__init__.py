"""Command-line entry points: ``train.py`` / ``rgbdpose-train`` and ``eval.py`` / ``rgbdpose-eval``.

Hydra composes the config and runs sweeps. The config is three layers, as in
:func:`rgbdpose.config.load_config`: the schema, a YAML file (``--config FILE``, or Hydra's
``--config-name``), then the ``key=value`` overrides in Hydra's grammar. ``-m`` makes a sweep
of every combination of comma-separated values (``kernels.normalize=cosine,none``), run one
after the other, or in parallel with ``hydra/launcher=joblib``. Hydra never changes the
working directory here, and its run folder is the run folder: ``runs/<timestamp>/`` (or
``out=``) for one run, ``runs/<timestamp>/<swept values>/`` (or ``<out>/<swept values>/``, e.g. ``kernels.normalize=none``) for the
runs of a sweep, each with Hydra's record of its overrides in ``.hydra/``.

Every job of a sweep is composed and validated before the first one starts, so a bad key or
a bad value anywhere in the sweep stops it before any work.

Errors a user can fix (a config typo, a missing data root, a damaged file, too few images)
print one readable line and exit with status 2; ``--debug`` shows the traceback instead.
An out-of-memory error exits with status 3 and a hint of which setting to lower.

Modules: :mod:`.commands` (the two commands), :mod:`.compose` (the config through Hydra),
:mod:`.errors` (errors as one line and an exit status). See docs/usage.md.
"""

from .commands import eval_main, train_main
from .errors import EXIT_OOM, EXIT_USER_ERROR, run_command

__all__ = ["train_main", "eval_main", "run_command", "EXIT_USER_ERROR", "EXIT_OOM"]
