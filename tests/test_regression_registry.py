"""The method registry: consistent rows, every consumer reads it, and each row's declarations are what its
method does when fitted."""

from dataclasses import replace

import pytest

from rgbdpose.regression import registry as methods
from rgbdpose.config import ConfigError, load_config
from rgbdpose.regression.registry import REGISTRY, spec


def test_rows_are_unique_and_complete():
    assert len({m.name for m in REGISTRY}) == len({m.key for m in REGISTRY}) == len(REGISTRY)
    for m in REGISTRY:
        assert set(m.kernels) <= {"rgb", "depth"}
        assert (m.weighting.name == "fixed") == (m.fixed_weights is not None), m.name
        if m.fixed_weights is not None:
            assert sum(m.fixed_weights) == pytest.approx(1.0)
            # a fixed weight is zero exactly on the kernels the method does not read
            assert [w > 0 for w in m.fixed_weights] == [k in m.kernels for k in ("rgb", "depth")], m.name
        assert (m.regressor.name == "cnn") == (not m.kernels) == (m.weighting.name == "none"), m.name
    with pytest.raises(KeyError, match="choose from dhog, gsgb"):
        spec("svm")


def test_table_labels_match_the_papers_table_1():
    from rgbdpose.report.table import PAPER_TABLE1

    paper = [row[0] for row in PAPER_TABLE1[:5]]  # the paper's five methods, in its order
    ours = [methods.LABELS[k] for k in methods.TABLE_ORDER if k not in ("MKL-learned", "MKL-select")]
    assert ours == paper


def test_config_pipeline_table_and_figures_read_the_registry():
    from rgbdpose.report import canvas, table

    assert list(load_config(None).methods) == [m.name for m in REGISTRY if m.default]
    for m in REGISTRY:  # mkl-ard reads the exact set kernel (a config error with the default rff)
        extra = ["kernels.set_kernel=exact"] if m.name == "mkl-ard" else []
        assert list(load_config(None, [f"methods=[{m.name}]", *extra]).methods) == [m.name]
    with pytest.raises(ConfigError, match="unknown method 'mkl-x'.*mkl-ca"):
        load_config(None, ["methods=[mkl-x]"])
    assert table.ordered_methods(["NN-pose", "MKL-M", "dHOG", "CNN-RGBD"]) == ["dHOG", "MKL-M", "NN-pose", "CNN-RGBD"]
    assert table.method_label("MKL-CA") == "MKL-CA (RGB+D)" and table.method_label("NN-pose") == "NN-pose"
    assert canvas.method_color("MKL-F", 0) == "tab:green"
    assert canvas.method_color("NN-pose-GB", 1) == canvas.SPARE_COLORS[1]  # no colour of its own


# ------------------------------------------------------------------ what a row declares is what its method does
@pytest.fixture(scope="module")
def fitted(synthetic_split, synthetic, cosine):
    """The kernel methods fitted once on the synthetic split (fixed λ and scales, a few learning steps), and
    the test images three ways: as they are, with another pose's visual features, with another pose's dHOG."""
    import numpy as np

    from rgbdpose.kernels.stage import ImageKernels
    from rgbdpose.regression.pose import PoseRegressor
    from rgbdpose.regression.search.searches import ARDSearch, DepthBranchSearch
    from rgbdpose.regression.settings import LearnedSettings, RegressionSettings

    train, test, emb = synthetic_split
    kernels = ImageKernels(emb, train, cosine)
    settings = RegressionSettings(tuning="fixed", learned=LearnedSettings(steps=5, scale_evaluations=2))
    # the end-to-end searches (mkl-ard, mkl-depth-e2e) are left to test_regression_strategies: they cost most here
    regs = {m: PoseRegressor(m, settings).fit(train, kernels) for m in methods.KERNEL_METHODS
            if not isinstance(spec(m).search, (ARDSearch, DepthBranchSearch))}
    other = synthetic(np.arange(0, 360, 10.0) + 185, [2] * len(test), 5)  # the opposite poses
    swapped = {"rgb": replace(test, gb=other.gb, keypoints=other.keypoints), "depth": replace(test, dhog=other.dhog)}
    return regs, kernels, test, swapped


def _angle_change(a, b) -> float:
    import numpy as np

    return float(np.abs((a - b + 180) % 360 - 180).max())


@pytest.mark.parametrize("which", ["rgb", "depth"])
def test_a_method_reads_exactly_the_kernels_its_row_names(fitted, which):
    """Another pose's features in one kernel leave a method's test predictions unchanged exactly when its row does not
    name that kernel (or its fitted weight on it is zero)."""
    regs, kernels, test, swapped = fitted
    assert len(regs) >= 13
    side = ("rgb", "depth").index(which)
    for name, reg in regs.items():
        m = spec(name)
        reads = which in m.kernels and (reg.weights_ is None or float(reg.weights_[side]) > 0)
        change = _angle_change(reg.predict(swapped[which], kernels), reg.predict(test, kernels))
        if reads:
            assert change > 1.0, (name, which, change)
        else:
            assert change < 1e-9, (name, which, change)
            assert which in m.kernels or float(reg.weights_[side]) == 0.0, name


def test_fixed_weights_are_the_fitted_weights_and_only_theirs_are(fitted):
    regs = fitted[0]
    for name, reg in regs.items():
        m = spec(name)
        if m.fixed_weights is not None:
            assert reg.weights_.tolist() == list(m.fixed_weights), name
        elif m.weighting.name == "joint":
            assert reg.weights_ is None, name
        else:  # obtained from the data: a point of the (rgb, depth) line (alignf's QP may pick a corner)
            assert reg.weights_.shape == (2,) and float(reg.weights_.sum()) == pytest.approx(1.0), name
            assert bool((reg.weights_ >= 0).all()), (name, reg.weights_)


def test_weight_sweep_markers_are_ridge_fits_on_one_combined_kernel(fitted):
    """A row drawn as a marker on the weight sweep fits one kernel ridge on Σ η_m K_m with weights it
    obtained; every other kernel row fits something else or keeps weights it was given."""
    from rgbdpose.regression import KernelRidge

    regs = fitted[0]
    markers = [spec(n).key for n, reg in regs.items() if spec(n).sweep_marker]
    assert {"MKL-F", "MKL-M", "MKL-learned", "MKL-avg", "MKL-CA"} <= set(markers)
    for name, reg in regs.items():
        one_ridge = isinstance(reg.regressor_, KernelRidge) and reg.weights_ is not None
        obtained = spec(name).fixed_weights is None
        assert spec(name).sweep_marker == (one_ridge and obtained), name
