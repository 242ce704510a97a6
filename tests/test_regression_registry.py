"""The method registry: consistent rows, and every consumer reads it."""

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
    for m in REGISTRY:
        assert list(load_config(None, [f"methods=[{m.name}]"]).methods) == [m.name]
    with pytest.raises(ConfigError, match="unknown method 'mkl-x'.*mkl-ca"):
        load_config(None, ["methods=[mkl-x]"])
    assert methods.KERNEL_METHODS == tuple(m.name for m in REGISTRY if m.regressor.name != "cnn")
    assert table.ordered_methods(["NN-pose", "MKL-M", "dHOG", "CNN-RGBD"]) == ["dHOG", "MKL-M", "NN-pose", "CNN-RGBD"]
    assert table.method_label("MKL-CA") == "MKL-CA (RGB+D)" and table.method_label("NN-pose") == "NN-pose"
    assert canvas.method_color("MKL-F", 0) == "tab:green"
    assert canvas.method_color("NN-pose-GB", 1) == canvas.SPARE_COLORS[1]  # no colour of its own


def test_weight_sweep_markers_are_the_combined_ridge_weightings():
    markers = [m.key for m in REGISTRY if m.sweep_marker]
    assert markers[:5] == ["MKL-F", "MKL-M", "MKL-learned", "MKL-avg", "MKL-CA"]
    # the rule, for any row added later: a weighted kernel-ridge method is marked, nothing else
    for m in REGISTRY:
        weighted = m.regressor.name == "kernel-ridge" and m.weighting.name not in ("fixed", "joint", "none")
        assert m.sweep_marker == weighted, m.name
