"""The stage settings are the only schema: the config is derived from them and checked by them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal, Optional, Tuple

import pytest
from omegaconf import OmegaConf

from rgbdpose.config import Config, ConfigError, load_config, to_container
from rgbdpose.embedding.settings import EmbeddingSettings
from rgbdpose.kernels.settings import KernelSettings
from rgbdpose.regression.settings import HELDOUT_SCHEMES, LearnedSettings, RegressionSettings
from rgbdpose.settings import SettingsError, choices, from_config, positive, schema_of, setting, to_dict, validate


@dataclass(frozen=True)
class Inner:
    mode: Literal["a", "b"] = "a"
    rate: float = setting(0.5, check=positive)

    def __post_init__(self):
        validate(self, "outer.inner")


@dataclass(frozen=True)
class Outer:
    size: Optional[int] = None
    grid: Tuple[float, ...] = (1.0, 2.0)
    pick: Optional[Literal["x", "y"]] = None
    seed: int = setting(0, config=False)
    inner: Inner = field(default_factory=Inner)

    def __post_init__(self):
        validate(self, "outer")


def test_schema_has_the_config_fields_and_defaults_of_the_settings_class():
    node = OmegaConf.structured(schema_of(Outer))
    assert list(node.keys()) == ["size", "grid", "pick", "inner"]  # seed is the caller's
    assert OmegaConf.to_container(node) == {"size": None, "grid": [1.0, 2.0], "pick": None,
                                            "inner": {"mode": "a", "rate": 0.5}}
    # OmegaConf types the derived fields: a wrong type fails while merging
    with pytest.raises(Exception, match="rate"):
        OmegaConf.merge(node, {"inner": {"rate": "fast"}})
    with pytest.raises(Exception, match="unknown|not in"):
        OmegaConf.merge(node, {"nope": 1})


def test_from_config_builds_the_frozen_object_and_runs_its_checks():
    node = OmegaConf.merge(OmegaConf.structured(schema_of(Outer)), {"grid": [3], "inner": {"mode": "b"}})
    obj = from_config(Outer, node, seed=7)
    assert obj == Outer(grid=(3.0,), seed=7, inner=Inner(mode="b"))
    assert isinstance(obj.grid, tuple) and isinstance(obj.inner, Inner)
    with pytest.raises(SettingsError, match=r"outer.inner.mode='c' is not one of a, b"):
        from_config(Outer, {"inner": {"mode": "c"}})
    with pytest.raises(SettingsError, match=r"outer.inner.rate must be > 0, got -1"):
        Inner(rate=-1)
    with pytest.raises(SettingsError, match=r"outer.pick='z' is not one of x, y, null"):
        Outer(pick="z")
    assert choices(Outer, "pick") == ("x", "y", None)
    assert to_dict(Outer()) == {"size": None, "grid": [1.0, 2.0], "pick": None, "seed": 0,
                                "inner": {"mode": "a", "rate": 0.5}}


def test_the_run_config_is_the_stages_settings():
    """Every section of the loaded default config is its stage's default object, field by field:
    the defaults are written once, in the stage."""
    assert load_config() == Config()
    s = load_config(overrides=["embedding.dhog_dim=20", "regression.learned.steps=7", "kernels.normalize=none",
                               "seed=3"])
    assert isinstance(s, Config)
    assert s.embedding == EmbeddingSettings(dhog_dim=20)
    assert s.regression == RegressionSettings(learned=LearnedSettings(steps=7))
    assert s.kernels == KernelSettings(normalize="none", seed=3)  # the stage's seed is the run's
    stage_fields = {f.name for f in dataclasses.fields(KernelSettings) if f.metadata.get("config", True)}
    assert set(to_container(s)["kernels"]) == stage_fields


@pytest.mark.parametrize("override, message", [
    ("regression.heldout=bootstrap", "regression.heldout='bootstrap' is not one of " + ", ".join(HELDOUT_SCHEMES)),
    ("regression.learned.steps=0", "regression.learned.steps must be"),
    ("embedding.solver=qr", "embedding.solver='qr' is not one of auto, eigh, lobpcg, eigsh"),
    ("cnn.warmup=1", r"cnn.warmup must be in \[0, 1\)"),
    ("embedding.dhog_oos_neighbors=0", "embedding.dhog_oos_neighbors must be None or a positive integer"),
    ("kernels.seed=1", "Key 'seed' not in"),
])
def test_config_errors_come_from_the_stage_checks(override, message):
    with pytest.raises(ConfigError, match=message):
        load_config(overrides=[override])


def test_a_run_folder_from_before_the_retired_keys_still_loads(tmp_path):
    # config.yaml of a run written before 2026-12-22 holds the retired keys at their one remaining value
    from rgbdpose.config import ConfigError, load_config
    from rgbdpose.settings import RETIRED_KEYS

    old = tmp_path / "config.yaml"
    old.write_text("regression:\n  alpha: 0.02\n  fold_embedding: refit\n  learned:\n    lr: 0.05\n    optimizer: lbfgs\n")
    cfg = load_config(old)
    assert cfg.regression.alpha == 0.02 and not hasattr(cfg.regression, "fold_embedding")
    assert set(RETIRED_KEYS) == {"regression.fold_embedding", "regression.learned.optimizer", "regression.learned.lr"}
    old.write_text("regression:\n  fold_embedding: shared\n")
    with pytest.raises(ValueError, match="regression.fold_embedding=shared .*retired"):
        load_config(old)
