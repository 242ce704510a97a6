"""The method registry: one row per pose method, read by every part that names a method.

Each :class:`MethodSpec` says what the config calls the method (``methods=[mkl-f]``), its key
in ``metrics.json`` and ``predictions.csv`` (``MKL-F``), its row label in the results table,
its colour in the figures, which kernels it uses, how its kernel weights are obtained and
which regressor fits it. Config validation, the pipeline, the experiment, the table, the
figures and TensorBoard read this table instead of keeping their own lists, so adding a
weighting scheme is one entry here and one weight function.

This module holds plain data only (no torch), so the lowest layers can import it.

Example:
    >>> spec("mkl-f").key, spec("mkl-f").label
    ('MKL-F', 'MKL-F (RGB+D)')
    >>> spec("dhog").fixed_weights
    (0.0, 1.0)
    >>> [m.key for m in REGISTRY if m.default]
    ['dHOG', 'gsGB', 'MKR', 'MKL-F', 'MKL-M', 'MKL-learned']
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

__all__ = [
    "MethodSpec",
    "REGISTRY",
    "spec",
    "by_key",
    "METHOD_NAMES",
    "DEFAULT_METHODS",
    "KERNEL_METHODS",
    "FIXED_WEIGHTS",
    "TABLE_ORDER",
    "LABELS",
    "COLORS",
    "ARROW_RGBD",
    "ARROW_RGB",
]

#: How a method's (rgb, depth) kernel weights are obtained.
Weighting = Literal[
    "fixed",  # constant weights (single-kernel and nearest-pose methods)
    "joint",  # no weights: MKR's joint ridge on [K | G] (paper eq. 3)
    "f-measure",  # kernel-target alignment (paper eq. 4)
    "m-measure",  # held-out error of each single-kernel ridge (paper eq. 4)
    "learned",  # on the simplex, by gradient descent on a held-out ridge loss
    "average",  # (1/2, 1/2)
    "centered-alignment",  # Cortes et al. 2012
    "none",  # no kernels at all (the CNN)
]
#: Which model turns (combined) kernels into poses.
Regressor = Literal["kernel-ridge", "multi-kernel-ridge", "nearest-pose", "cnn"]


@dataclass(frozen=True)
class MethodSpec:
    """One pose method.

    Attributes:
        name: the config's name, ``methods=[<name>]``.
        key: the ``metrics.json`` / ``predictions.csv`` key.
        label: the results-table row label (the modality in brackets, as in the paper).
        color: a matplotlib colour for every figure, or None for the next spare colour.
        kernels: the image kernels it reads, of ``("rgb", "depth")``; empty for the CNN.
        weighting: how the kernel weights are obtained (see ``Weighting``).
        regressor: the model fitted on the (combined) kernels (see ``Regressor``).
        fixed_weights: the (rgb, depth) weights of a ``"fixed"`` method.
        default: fitted by the default run, and shown first in the table in registry order
            (the paper's Table 1 rows plus MKL-learned).
    """

    name: str
    key: str
    label: str
    color: Optional[str]
    kernels: tuple[str, ...]
    weighting: Weighting
    regressor: Regressor
    fixed_weights: Optional[tuple[float, float]] = None
    default: bool = False

    @property
    def sweep_marker(self) -> bool:
        """Its weights are one point η_rgb of the (rgb, depth) line, drawn as a marker on the
        kernel-weight sweep: a ridge on a combined kernel whose weights are not a fixed corner."""
        return self.regressor == "kernel-ridge" and self.weighting not in ("fixed", "joint", "none")


_BOTH = ("rgb", "depth")

#: Every method, in the order the config lists them.
REGISTRY: tuple[MethodSpec, ...] = (
    MethodSpec("dhog", "dHOG", "dHOG (Depth)", "tab:brown", ("depth",), "fixed", "kernel-ridge", (0.0, 1.0), True),
    MethodSpec("gsgb", "gsGB", "gsGB (RGB)", "tab:blue", ("rgb",), "fixed", "kernel-ridge", (1.0, 0.0), True),
    MethodSpec("mkr", "MKR", "MKR (RGB+D)", "tab:orange", _BOTH, "joint", "multi-kernel-ridge", default=True),
    MethodSpec("mkl-f", "MKL-F", "MKL-F (RGB+D)", "tab:green", _BOTH, "f-measure", "kernel-ridge", default=True),
    MethodSpec("mkl-m", "MKL-M", "MKL-M (RGB+D)", "tab:red", _BOTH, "m-measure", "kernel-ridge", default=True),
    MethodSpec("mkl-learned", "MKL-learned", "MKL-learned (RGB+D)", "tab:purple", _BOTH, "learned", "kernel-ridge",
               default=True),
    MethodSpec("mkl-avg", "MKL-avg", "MKL-avg (RGB+D)", "tab:olive", _BOTH, "average", "kernel-ridge"),
    MethodSpec("mkl-ca", "MKL-CA", "MKL-CA (RGB+D)", "tab:cyan", _BOTH, "centered-alignment", "kernel-ridge"),
    # the baselines' modality is not fixed by their name: their labels are their keys
    MethodSpec("nn-pose", "NN-pose", "NN-pose", "tab:pink", _BOTH, "fixed", "nearest-pose", (0.5, 0.5)),
    MethodSpec("nn-pose-dhog", "NN-pose-dHOG", "NN-pose-dHOG", None, ("depth",), "fixed", "nearest-pose", (0.0, 1.0)),
    MethodSpec("nn-pose-gb", "NN-pose-GB", "NN-pose-GB", None, ("rgb",), "fixed", "nearest-pose", (1.0, 0.0)),
    MethodSpec("cnn-rgbd", "CNN-RGBD", "CNN-RGBD", "tab:gray", (), "none", "cnn"),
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
FIXED_WEIGHTS: dict[str, tuple[float, float]] = {m.name: m.fixed_weights for m in REGISTRY if m.weighting == "fixed"}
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
