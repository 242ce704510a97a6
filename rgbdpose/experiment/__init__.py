"""The experiment engine: what ``train.py`` and ``eval.py`` call.

``run_training(cfg)`` finds (or renders) the data, splits it by the protocol (train on
videos 1 and 4, the 30° and 60° elevations; test on video 2, the 45° elevation), and for
every category (or instance) computes descriptors, fits the embeddings once, fits every
requested method on them, and predicts the test images. It writes into the run folder:

- ``config.yaml``: the resolved config
- ``models/<group>.pt``: plain-type checkpoints (embedding + every method's regressor)
- ``groups/<group>.pt``: a finished group's result, which a resumed run reuses
- ``predictions.csv``: one row per test image and method
- ``metrics.json``: the Table 1 summaries (see :mod:`rgbdpose.evaluation.metrics`)
- ``tb/``: TensorBoard events; ``figures/``: PNGs

``run_evaluation(run_dir, cfg)`` re-predicts from the saved models without refitting, into
``<run>/eval/videos-<v>/`` (its own ``metrics.json``, ``predictions.csv``, ``config.yaml``).

The modules, in the order a run uses them:

- :mod:`.environment`: the device, the commit, per-group seeds, stage timing
- :mod:`.inputs`: the data root, the datasets, the groups, cached descriptors
- :mod:`.fitting`: one group's embeddings, kernels, methods and CNN
- :mod:`.results`: the typed per-group result and its saved state
- :mod:`.summary`: the metrics, computed once from the results
- :mod:`.artifacts`: the run folder's files (checkpoints, resume markers, CSV, metrics.json)
- :mod:`.reporting`: the printed table, the figures and TensorBoard
- :mod:`.runner` (``run_training``) and :mod:`.evaluation` (``run_evaluation``)
"""

from rgbdpose.errors import ExperimentError

from .artifacts import eval_dir
from .environment import resolve_device
from .evaluation import run_evaluation
from .runner import run_training

__all__ = ["run_training", "run_evaluation", "eval_dir", "ExperimentError", "resolve_device"]
