"""The method registry: one row per pose method, read by every part that names a method.

Each :class:`MethodSpec` says what the config calls the method (``methods=[mkl-f]``), its key
in ``metrics.json`` and ``predictions.csv`` (``MKL-F``), its row label in the results table,
its colour in the figures, which kernels it uses, and its behaviour: how its kernel weights are
obtained, how its hyperparameters are searched and which regressor fits it, as the strategy
objects of :mod:`rgbdpose.regression.search.searches`, which
:class:`rgbdpose.regression.pose.PoseRegressor` calls. Config validation, the pose regressor, the
experiment, the table, the figures, TensorBoard, the benchmarks and the scripts read this table
instead of keeping their own lists, so adding a weighting scheme is one entry here and one
weighting (a :class:`~rgbdpose.regression.search.searches.Weighting` subclass or a closed-form weight
function).

It imports only :mod:`rgbdpose.regression.search.searches`, which imports nothing above the
regression algebra, so every layer from the regressor up may read it.

Example:
    >>> spec("mkl-f").key, spec("mkl-f").label
    ('MKL-F', 'MKL-F (RGB+D)')
    >>> spec("dhog").fixed_weights
    (0.0, 1.0)
    >>> [m.key for m in REGISTRY if m.default]
    ['dHOG', 'gsGB', 'MKR', 'MKL-F', 'MKL-M', 'MKL-learned', 'MKL-select']
    >>> spec("mkl-m").weighting.name, spec("mkl-m").search.name, spec("mkl-m").regressor.name
    ('m-measure', 'grid', 'kernel-ridge')
    >>> BASELINE
    'gsGB'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from rgbdpose.regression.ridge.fits import CNNFit, KernelRidgeFit, MultiKernelRidgeFit, NearestPoseFit, RegressorFit
from rgbdpose.regression.search.searches import (ARDSearch, ConfiguredSearch, DepthBranchSearch, GridSearch, LearnedSearch,
                                                 Search)
from rgbdpose.regression.weighting.weightings import (ClosedFormWeighting, FixedWeighting, JointWeighting, LearnedWeighting,
                                                      MMeasureWeighting, NoWeighting, PerformanceWeighting, SelectWeighting, GatedWeighting,
                                                      ShiftWeighting, CheckedShiftWeighting, Weighting)

__all__ = [
    "MethodSpec",
    "REGISTRY",
    "spec",
    "by_key",
    "METHOD_NAMES",
    "DEFAULT_METHODS",
    "KERNEL_METHODS",
    "FIXED_WEIGHTS",
    "BASELINE",
    "names",
    "TABLE_ORDER",
    "LABELS",
    "COLORS",
    "ARROW_RGBD",
    "ARROW_RGB",
]

@dataclass(frozen=True)
class MethodSpec:
    """One pose method.

    Attributes:
        name: the config's name, ``methods=[<name>]``.
        key: the ``metrics.json`` / ``predictions.csv`` key.
        label: the results-table row label (the modality in brackets, as in the paper).
        color: a matplotlib colour for every figure, or None for the next spare colour.
        kernels: the image kernels it reads, of ``("rgb", "depth")``; empty for the CNN.
        weighting: how its (rgb, depth) kernel weights are obtained (a ``Weighting``; its ``name``
            says which: ``"fixed"``, ``"joint"``, ``"f-measure"``, ``"m-measure"``, ...).
        search: how its hyperparameters are chosen (a ``Search``; None for the CNN).
        regressor: the model fitted on the (combined) kernels (a ``RegressorFit``).
        default: fitted by the default run, and shown first in the table in registry order
            (the paper's Table 1 rows plus MKL-learned and MKL-select, the one-standard-error
            selection protocol v3 tested).
        baseline: the method every comparison is against (paired differences in ``metrics.json``
            and in ``rgbdpose.report.compare``); exactly one row has it.
    """

    name: str
    key: str
    label: str
    color: Optional[str]
    kernels: tuple[str, ...]
    weighting: Weighting
    search: Optional[Search]
    regressor: RegressorFit
    default: bool = False
    baseline: bool = False

    @property
    def fixed_weights(self) -> Optional[tuple[float, float]]:
        """The (rgb, depth) weights of a fixed-weight method, else None."""
        return self.weighting.values if isinstance(self.weighting, FixedWeighting) else None

    @property
    def sweep_marker(self) -> bool:
        """Its weights are one point η_rgb of the (rgb, depth) line, drawn as a marker on the
        kernel-weight sweep: a ridge on a combined kernel whose weights are not a fixed corner."""
        return isinstance(self.regressor, KernelRidgeFit) and self.weighting.combines


_BOTH = ("rgb", "depth")

_RIDGE, _MKR, _NEAREST = KernelRidgeFit(), MultiKernelRidgeFit(), NearestPoseFit()
_GRID = GridSearch()

#: Every method, in the order the config lists them.
REGISTRY: tuple[MethodSpec, ...] = (
    MethodSpec("dhog", "dHOG", "dHOG (Depth)", "tab:brown", ("depth",), FixedWeighting((0.0, 1.0)), _GRID, _RIDGE,
               default=True),
    MethodSpec("gsgb", "gsGB", "gsGB (RGB)", "tab:blue", ("rgb",), FixedWeighting((1.0, 0.0)), _GRID, _RIDGE,
               default=True, baseline=True),
    MethodSpec("mkr", "MKR", "MKR (RGB+D)", "tab:orange", _BOTH, JointWeighting(), _GRID, _MKR, default=True),
    MethodSpec("mkl-f", "MKL-F", "MKL-F (RGB+D)", "tab:green", _BOTH, ClosedFormWeighting("f-measure"), _GRID, _RIDGE,
               default=True),
    MethodSpec("mkl-m", "MKL-M", "MKL-M (RGB+D)", "tab:red", _BOTH, MMeasureWeighting(), _GRID, _RIDGE, default=True),
    MethodSpec("mkl-learned", "MKL-learned", "MKL-learned (RGB+D)", "tab:purple", _BOTH, LearnedWeighting(),
               LearnedSearch(), _RIDGE, default=True),
    MethodSpec("mkl-avg", "MKL-avg", "MKL-avg (RGB+D)", "tab:olive", _BOTH, ClosedFormWeighting("average"), _GRID,
               _RIDGE),
    MethodSpec("mkl-ca", "MKL-CA", "MKL-CA (RGB+D)", "tab:cyan", _BOTH, ClosedFormWeighting("centered-alignment"),
               _GRID, _RIDGE),
    # the MKL literature's weightings beside the paper's (docs/regression.md "Kernel weights")
    MethodSpec("mkl-alignf", "MKL-alignf", "MKL-alignf (RGB+D)", "darkgoldenrod", _BOTH, ClosedFormWeighting("alignf"),
               _GRID, _RIDGE),
    MethodSpec("mkl-pwmk", "MKL-PWMK", "MKL-PWMK (RGB+D)", "slategray", _BOTH, PerformanceWeighting(), _GRID, _RIDGE),
    MethodSpec("mkl-select", "MKL-select", "MKL-select (RGB+D)", "crimson", _BOTH, SelectWeighting(), _GRID, _RIDGE,
               default=True),
    MethodSpec("mkl-gated", "MKL-gated", "MKL-gated (RGB+D)", "darkorange", _BOTH, GatedWeighting(), _GRID, _RIDGE),
    # mkl-gated, then one held-out move towards the visual kernel past a threshold (protocol v7)
    MethodSpec("mkl-gated-shift", "MKL-gated-shift", "MKL-gated-shift (RGB+D)", "olivedrab", _BOTH, ShiftWeighting(),
               _GRID, _RIDGE),
    # mkl-gated-shift whose gate closures must keep a kernel that beats chance on held-out data (protocol v8)
    MethodSpec("mkl-checked-shift", "MKL-checked-shift", "MKL-checked-shift (RGB+D)", "teal", _BOTH,
               CheckedShiftWeighting(), _GRID, _RIDGE),
    # mkl-gated's test first, then mkl-learned's descent where both kernels pass (docs/learning.md)
    MethodSpec("mkl-gated-learned", "MKL-gated-learned", "MKL-gated-learned (RGB+D)", "sienna", _BOTH,
               LearnedWeighting(gate=True), LearnedSearch(), _RIDGE),
    # learned end to end (#23, docs/learning.md): one bandwidth per embedding dimension from
    # mkl-learned's solution; the depth branch from the dHOG descriptor on, fused with the fixed K
    MethodSpec("mkl-ard", "MKL-ARD", "MKL-ARD (RGB+D)", "indigo", _BOTH, LearnedWeighting(), ARDSearch(), _RIDGE),
    MethodSpec("mkl-depth-e2e", "MKL-depth-e2e", "MKL-depth-e2e (RGB+D)", "teal", _BOTH, LearnedWeighting(),
               DepthBranchSearch(), _RIDGE),
    # the baselines' modality is not fixed by their name: their labels are their keys
    MethodSpec("nn-pose", "NN-pose", "NN-pose", "tab:pink", _BOTH, FixedWeighting((0.5, 0.5)), ConfiguredSearch(),
               _NEAREST),
    MethodSpec("nn-pose-dhog", "NN-pose-dHOG", "NN-pose-dHOG", None, ("depth",), FixedWeighting((0.0, 1.0)),
               ConfiguredSearch(), _NEAREST),
    MethodSpec("nn-pose-gb", "NN-pose-GB", "NN-pose-GB", None, ("rgb",), FixedWeighting((1.0, 0.0)),
               ConfiguredSearch(), _NEAREST),
    MethodSpec("cnn-rgbd", "CNN-RGBD", "CNN-RGBD", "tab:gray", (), NoWeighting(), None, CNNFit()),
)

_BY_NAME = {m.name: m for m in REGISTRY}
_BY_KEY = {m.key: m for m in REGISTRY}


def spec(name: str) -> MethodSpec:
    """The spec of a config method name; an unknown name raises ``KeyError`` naming the choices."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown method {name!r}; choose from {', '.join(_BY_NAME)}") from None


def by_key(key: str) -> MethodSpec | None:
    """The spec of a ``metrics.json`` key, or None for a key no method has."""
    return _BY_KEY.get(key)


#: Config names of every method.
METHOD_NAMES: tuple[str, ...] = tuple(_BY_NAME)
#: What ``methods`` defaults to.
DEFAULT_METHODS: tuple[str, ...] = tuple(m.name for m in REGISTRY if m.default)
#: The methods :class:`rgbdpose.regression.pose.PoseRegressor` fits (everything on the image kernels).
KERNEL_METHODS: tuple[str, ...] = tuple(m.name for m in REGISTRY if m.kernels)
#: (rgb, depth) weights of the fixed-weight methods.
FIXED_WEIGHTS: dict[str, tuple[float, float]] = {m.name: m.fixed_weights for m in REGISTRY if m.fixed_weights}
#: The metrics key of the method every comparison is against.
BASELINE: str = next(m.key for m in REGISTRY if m.baseline)
#: Metrics keys that lead the results table, in this order; others follow as they come.
TABLE_ORDER: tuple[str, ...] = tuple(m.key for m in REGISTRY if m.default)
#: Table label of every metrics key.
LABELS: dict[str, str] = {m.key: m.label for m in REGISTRY}
#: Figure colour of the metrics keys that have one.
COLORS: dict[str, str] = {m.key: m.color for m in REGISTRY if m.color is not None}
#: The pose-arrow figure (the paper's Fig. 1) draws the first of these that the run has as
#: "RGB+D", against ``ARROW_RGB`` as "RGB only".
ARROW_RGBD: tuple[str, ...] = ("MKL-F", "MKL-M", "MKR", "MKL-learned")
ARROW_RGB = "gsGB"


def names(*, kernels: bool | None = None, default: bool | None = None, regressor: str | None = None) -> list[str]:
    """Config names of the registry's methods, in registry order, filtered by what they are.

    Args:
        kernels: True for the methods on the image kernels (False: the others).
        default: True for the default run's methods (False: the others).
        regressor: only the methods of this regressor (``"kernel-ridge"``, ``"nearest-pose"``, ...).

    Example:
        >>> names(regressor="nearest-pose")
        ['nn-pose', 'nn-pose-dhog', 'nn-pose-gb']
    """
    return [m.name for m in REGISTRY
            if (kernels is None or bool(m.kernels) == kernels) and (default is None or m.default == default)
            and (regressor is None or m.regressor.name == regressor)]
