import pytest

from rgbdpose.config import ConfigError, load_config


def test_defaults_and_overrides(tmp_path):
    cfg = load_config(None, ["methods=[mkl-f,mkl-learned]", "seed=3", "data.skip_bad=true", "regression.alpha=0.5"])
    assert list(cfg.methods) == ["mkl-f", "mkl-learned"]
    assert cfg.seed == 3 and cfg.data.skip_bad is True and cfg.regression.alpha == 0.5
    assert cfg.embedding.gb_dim == 100 and cfg.embedding.dhog_dim == 75  # the paper's dimensions
    assert cfg.data.turntable.rgb_degradation == "none"
    assert load_config(None, ["data.turntable.rgb_degradation=kinect"]).data.turntable.rgb_degradation == "kinect"


def test_yaml_file_then_override(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("seed: 5\nembedding:\n  gb_dim: 20\n")
    cfg = load_config(p, ["embedding.gb_dim=30"])
    assert cfg.seed == 5 and cfg.embedding.gb_dim == 30


@pytest.mark.parametrize(
    "override, words",
    [
        ("embeding.gb_dim=3", "embeding"),  # typo in a key
        ("seed=abc", "seed"),  # wrong type
        ("methods=[mkl-x]", "mkl-x"),  # unknown method
        ("device=tpu", "device"),
        ("embedding.feature_bandwidth=-1", "feature_bandwidth"),
        ("regression.alpha=0", "regression.alpha"),
        ("embedding.dhog_dim=0", "embedding.dhog_dim"),
        ("embedding.gb_dim=large", "embedding.gb_dim"),
        ("features.local=surf", "features.local"),
        ("features.sift_patch=0", "features.sift_patch"),
        ("seed", "key=value"),
        ("data.turntable.rgb_degradation=jpeg", "rgb_degradation"),
        ("threads=0", "threads"),
        ("threads=-2", "threads"),
        ("threads=1.5", "threads"),
        ("threads=many", "threads"),
        ("threads=true", "threads"),
    ],
)
def test_bad_values_are_named(override, words):
    with pytest.raises(ConfigError, match=words):
        load_config(None, [override])


def test_a_near_miss_key_gets_a_suggestion():
    with pytest.raises(ConfigError, match=r"embedding.gb_dimm.*Did you mean: 'gb_dim'\?"):
        load_config(None, ["embedding.gb_dimm=3"])
    with pytest.raises(ConfigError) as e:
        load_config(None, ["zzz=1"])
    assert "did you mean" not in str(e.value).lower()


def test_embedding_dimensions_accept_auto():
    cfg = load_config(None, ["embedding.gb_dim=auto", "embedding.dhog_dim=auto"])
    assert cfg.embedding.gb_dim == "auto" and cfg.embedding.dhog_dim == "auto"
    assert load_config(None, ["embedding.dhog_dim=20"]).embedding.dhog_dim == 20


def test_missing_file_and_required_root(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.yaml")
    p = tmp_path / "w.yaml"
    p.write_text("data:\n  root: null\n  require_root: true\n")
    with pytest.raises(ConfigError, match="data.root"):
        load_config(p)
    assert load_config(p, ["data.root=/x"]).data.root == "/x"


def test_config_is_read_only():
    cfg = load_config(None)
    with pytest.raises(Exception):
        cfg.seed = 4


def test_shipped_configs_load():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "configs"
    files = sorted(root.glob("*.yaml")) + sorted((root / "ablation").glob("*.yaml"))
    assert len(files) >= 7
    for f in files:
        overrides = ["data.root=/x"] if f.name == "washington.yaml" else []
        cfg = load_config(f, overrides)
        assert cfg.methods


def test_train_and_test_videos_must_not_overlap_for_training():
    from rgbdpose.config import check_protocol

    cfg = load_config(None, ["data.test_videos=[1]"])  # allowed for eval.py
    with pytest.raises(ConfigError, match="overlap"):
        check_protocol(cfg)
    check_protocol(load_config(None))


@pytest.mark.parametrize("override, message", [
    ("kernels.normalize=l2", "kernels.normalize"),
    ("kernels.train_rows=both", "kernels.train_rows"),
    ("kernels.depth_features=pca", "kernels.depth_features"),
    ("regression.tuning=bayes", "regression.tuning"),
    ("kernels.scale_grid=[1.0,-2.0]", "kernels.scale_grid"),
    ("regression.alpha_grid=[]", "regression.alpha_grid"),
])
def test_fusion_settings_are_checked(override, message):
    with pytest.raises(ConfigError, match=message.replace(".", r"\.")):
        load_config(None, [override])


def test_fusion_settings_defaults():
    cfg = load_config(None, [])
    assert cfg.regression.tuning == "fixed" and cfg.kernels.train_rows == "in-sample"
    assert cfg.kernels.depth_features == "embedding" and cfg.embedding.dhog_pose_prior is False
    assert list(cfg.kernels.scale_grid) == [0.25, 0.5, 1.0, 2.0, 4.0]


def test_approximate_knn_without_faiss_is_one_clear_line(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "faiss" else real(name, *a))
    with pytest.raises(ConfigError, match=r"^embedding.knn=approx needs faiss: pip install 'rgbdpose\[fast\]'") as e:
        load_config(None, ["embedding.knn=approx"])
    assert "\n" not in str(e.value)
    load_config(None, ["embedding.knn=exact"])  # the exact search needs no faiss


@pytest.mark.parametrize("value, expected", [("null", None), ("1", 1), ("3", 3), ("auto", "auto")])
def test_threads_values(value, expected):
    assert load_config(None, [f"threads={value}"]).threads == expected
    assert load_config(None).threads is None  # the default: torch's own choice


def test_bad_threads_is_one_line_naming_the_key():
    with pytest.raises(ConfigError) as e:
        load_config(None, ["threads=0"])
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("threads ") and "'auto'" in msg and "got 0" in msg


def test_default_yaml_is_the_code_defaults():
    """configs/default.yaml lists what a user edits, each at the code's default: composing it gives
    the dataclasses' defaults exactly, so the file and the code cannot drift apart."""
    from pathlib import Path

    import yaml

    from rgbdpose.config import Config

    path = Path(__file__).resolve().parents[1] / "configs" / "default.yaml"
    assert load_config(path) == Config()
    # and it restates no stage default a user would not edit (each default is written once)
    assert set(yaml.safe_load(path.read_text())) <= {"methods", "seed", "data"}


def test_renamed_keys_load_from_files_and_saved_states_and_are_named_on_the_command_line(tmp_path):
    """Each key renamed for readability (issue 32) loads under its new name from a file, an old run's
    config or a saved model, and an old name on the command line is an error that gives the new one."""
    from rgbdpose.config import RENAMED_KEYS
    from rgbdpose.regression.pose import PoseRegressor

    old = tmp_path / "old.yaml"
    old.write_text("embedding:\n  sigma_x: 0.3\n  sigma_f: 0.9\nfeatures:\n  gb_alpha: 0.6\n  gb_beta: 2.0\n"
                   "regression:\n  select: grid\n  bracket: false\n")
    cfg = load_config(old)
    assert (cfg.embedding.spatial_bandwidth, cfg.embedding.feature_bandwidth) == (0.3, 0.9)
    assert (cfg.features.gb_blur_slope, cfg.features.gb_blur_base) == (0.6, 2.0)
    assert cfg.regression.tuning == "grid" and cfg.regression.widen_at_edges is False
    for key, new in RENAMED_KEYS.items():
        with pytest.raises(ConfigError, match=f"{key} was renamed to {new}"):
            load_config(None, [f"{key}=1"])
    both = tmp_path / "both.yaml"
    both.write_text("regression:\n  select: grid\n  tuning: fixed\n")
    with pytest.raises(Exception, match="keep the new one"):
        load_config(both)
    with pytest.raises(ConfigError, match="retired"):
        load_config(None, ["regression.fold_embedding=shared"])
    # a saved model's settings from before the renames
    import torch

    from rgbdpose.regression.ridge.estimators import KernelRidge

    ridge = KernelRidge(alpha=0.1).fit(torch.eye(3, dtype=torch.float64), torch.ones(3, 2, dtype=torch.float64))
    state = {"params": {"method": "gsgb", "seed": 0, "settings": {"select": "grid", "bracket": False, "alpha": 0.1}},
             "hyperparameters": {"alpha": 0.1, "rgb_scale": 1.0, "depth_scale": 1.0, "weights": None},
             "regressor": ridge.to_state()}
    back = PoseRegressor.from_state(state)
    assert back.settings.tuning == "grid" and back.settings.widen_at_edges is False


def test_mkl_ard_with_the_rff_kernel_is_refused_before_the_run():
    with pytest.raises(ConfigError, match="mkl-ard .* add kernels.set_kernel=exact"):
        load_config(None, ["methods=[gsgb,mkl-ard]"])
    cfg = load_config(None, ["methods=[gsgb,mkl-ard]", "kernels.set_kernel=exact"])
    assert cfg.kernels.set_kernel == "exact"
