"""Slow, obvious reference implementations that several test modules compare against."""

import numpy as np
from scipy.spatial.distance import cdist


def ref_set_kernel(ya, va, yb, vb, sigma):
    """The mean-map set kernel by a loop over image pairs (scipy distances), valid features only."""
    out = np.zeros((len(ya), len(yb)))
    for i in range(len(ya)):
        for j in range(len(yb)):
            a, b = ya[i][va[i]].numpy(), yb[j][vb[j]].numpy()
            if len(a) and len(b):
                out[i, j] = np.exp(-cdist(a, b, "sqeuclidean") / (2 * sigma**2)).mean()
    return out


def load_benchmark(name):
    """The module of ``benchmarks/<name>.py`` (benchmarks are scripts, not a package)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
