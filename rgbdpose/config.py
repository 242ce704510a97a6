"""The run configuration: its schema, YAML loading, dotted overrides and validation.

A run's settings are :class:`Config`: the methods, the run folder, and one section per stage,
each section the stage's own frozen settings class (``data`` :class:`DataSettings`,
``features`` :class:`FeatureSettings`, ``embedding`` :class:`EmbeddingSettings`, ``kernels``
:class:`KernelSettings`, ``regression`` :class:`RegressionSettings`, ``report``
:class:`ReportSettings`, ``cnn`` :class:`CNNBaselineSettings`), which is the only place its fields, defaults and allowed values are
written. The OmegaConf/Hydra schema is derived from these classes
(:func:`rgbdpose.settings.schema_of`), so that an unknown key or a value of the wrong type is
rejected while composing, with the key named; then every section is built into its settings
object once, and a value outside what the stage allows is rejected by the stage's own check.
``configs/default.yaml`` (the embedded turntable set) and ``configs/washington.yaml`` (the real
RGB-D Object dataset) override the defaults; ``key=value`` arguments override the file.

Every choice the paper leaves open (docs/method.md marks them [recon]) is a named setting.
"""

from __future__ import annotations

import difflib
import importlib.util
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, Optional, Tuple

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

from rgbdpose.baselines.cnn.settings import CNNBaselineSettings
from rgbdpose.data.settings import DataSettings
from rgbdpose.embedding.settings import EmbeddingSettings
from rgbdpose.features.settings import FeatureSettings
from rgbdpose.kernels.settings import KernelSettings
from rgbdpose.regression.registry import DEFAULT_METHODS, METHOD_NAMES
from rgbdpose.regression.settings import RegressionSettings
from rgbdpose.report.settings import ReportSettings
from rgbdpose.settings import RENAMED_KEYS, RETIRED_KEYS, SettingsError, drop_retired, renamed_key_error, from_config, schema_instance, schema_of, setting, validate

__all__ = [
    "ConfigError",
    "RETIRED_KEYS",
    "RENAMED_KEYS",
    "check_override",
    "drop_retired",
    "Config",
    "settings",
    "load_config",
    "finalize_config",
    "explain_config_error",
    "register_schema",
    "SCHEMA_NAME",
    "default_run_dir",
    "check_protocol",
    "to_container",
    "to_yaml",
]


class ConfigError(ValueError):
    """A configuration value is missing, unknown or of the wrong type."""


def _methods(v) -> str | None:
    if not v:
        return "is empty: name at least one of " + ", ".join(METHOD_NAMES)
    unknown = [m for m in v if m not in METHOD_NAMES]
    return f"names unknown method {unknown[0]!r}; choose from {', '.join(METHOD_NAMES)}" if unknown else None


def _threads(v) -> str | None:
    if v is None or v == "auto" or (isinstance(v, int) and not isinstance(v, bool) and v > 0):
        return None
    return "must be null (torch's choice), 'auto' (the CPUs this process may run on) or a positive integer"


@dataclass(frozen=True)
class Config:
    """A run: the methods, where it writes, and every stage's settings (each defined in its stage)."""

    #: Config names of rgbdpose.regression.registry.REGISTRY; the default is its ``default`` rows.
    methods: Tuple[str, ...] = setting(DEFAULT_METHODS, check=_methods)
    #: Run folder; null = runs/<timestamp> (default_run_dir). In a sweep (train.py -m) the
    #: parent folder of the sweep's runs, which go to <out>/<swept values> (kernels.normalize=none).
    out: Optional[str] = None
    #: Where tensors live: auto = CUDA when available, else the CPU.
    device: Literal["auto", "cpu", "cuda"] = "auto"
    #: Seed of everything random in a run (iterative eigensolvers, folds, learned starts, the CNN).
    seed: int = 0
    #: torch.use_deterministic_algorithms(True, warn_only=True) for the run (docs/usage.md "Resuming, determinism").
    deterministic: bool = False
    #: torch's CPU threads per process, set once at run start (rgbdpose.experiment.environment
    #: .apply_threads): null = leave torch's choice (under torchrun: CPUs / processes per node),
    #: "auto" = the CPUs in this process's affinity (divided by the processes per node under
    #: torchrun), or a number. On a machine shared with other CPU-bound work use 1.
    threads: Any = setting(None, check=_threads)
    #: Progress bars (tqdm) on standard error.
    progress: bool = True
    data: DataSettings = field(default_factory=DataSettings)
    features: FeatureSettings = field(default_factory=FeatureSettings)
    embedding: EmbeddingSettings = field(default_factory=EmbeddingSettings)
    kernels: KernelSettings = field(default_factory=KernelSettings)
    regression: RegressionSettings = field(default_factory=RegressionSettings)
    cnn: CNNBaselineSettings = field(default_factory=CNNBaselineSettings)
    report: ReportSettings = field(default_factory=ReportSettings)

    def __post_init__(self) -> None:
        validate(self, "")
        if self.kernels.seed != self.seed:  # the random frequencies follow the run's seed
            object.__setattr__(self, "kernels", replace(self.kernels, seed=self.seed))


def _schema() -> DictConfig:
    return OmegaConf.structured(schema_of(Config))


def _validate(cfg: DictConfig) -> None:
    if cfg.data.require_root and cfg.data.root is None:
        raise ConfigError(
            "data.root is required by this config (the path of the RGB-D Object dataset's "
            "rgbd-dataset/ folder): add data.root=/path/to/rgbd-dataset"
        )
    try:  # every stage's settings are built once here, so each checks its own values
        settings(cfg)
    except SettingsError as e:
        raise ConfigError(str(e)) from None
    if cfg.embedding.knn == "approx" and importlib.util.find_spec("faiss") is None:
        from rgbdpose.embedding.knn import FAISS_MISSING

        raise ConfigError(FAISS_MISSING)
    if "mkl-ard" in list(cfg.methods) and cfg.kernels.set_kernel != "exact":
        # found here, not after the features and embeddings are made (the search says it again)
        raise ConfigError("methods: mkl-ard learns a bandwidth per embedding dimension of the exact set kernel; "
                          f"kernels.set_kernel is {cfg.kernels.set_kernel!r} (the default rff kernel has one "
                          "bandwidth): add kernels.set_kernel=exact")


def _did_you_mean(full_key: str | None) -> str:
    """``". Did you mean: 'embedding'?"`` for a misspelt key, else ``""``."""
    if not full_key:
        return ""
    parent, _, last = str(full_key).rpartition(".")
    node = _schema() if not parent else OmegaConf.select(_schema(), parent)
    if not isinstance(node, DictConfig):
        return ""
    close = difflib.get_close_matches(last, [str(k) for k in node.keys()], n=1, cutoff=0.6)
    return f". Did you mean: '{close[0]}'?" if close else ""


#: Config keys that were renamed: old -> new. The old key is an error that names the new one.
RENAMED = {"embedding.alpha": "embedding.spatial_weight"}


def explain_config_error(e: OmegaConfBaseException, where: str) -> ConfigError:
    """One line for an OmegaConf error: where it came from, the key, the message, a suggestion."""
    msg = str(e).splitlines()[0] if str(e).strip() else type(e).__name__
    key = getattr(e, "full_key", None)
    if key in RENAMED:
        return ConfigError(f"bad config {where}: {key} is now {RENAMED[key]} (renamed; same meaning)")
    at = f" (key {key})" if key else ""
    if "Did you mean" not in msg:  # OmegaConf >= 2.4 suggests by itself
        if isinstance(e, (ConfigKeyError, ConfigAttributeError)):
            msg += _did_you_mean(key)
    return ConfigError(f"bad config {where}{at}: {msg}")


def finalize_config(cfg: DictConfig) -> DictConfig:
    """Check a composed config against the schema, validate its values, make it read-only.

    The config is merged once more onto the bare schema, so that a key added on the way
    (Hydra's ``+key=value``) is rejected like any unknown key; then the value checks.

    Raises:
        ConfigError: an unknown key, a wrong type or a bad value, named.
    """
    try:
        # As a plain container: OmegaConf lets a node of the schema's own type carry extra keys.
        cfg = OmegaConf.merge(_schema(), OmegaConf.to_container(cfg, resolve=False))
    except OmegaConfBaseException as e:
        raise explain_config_error(e, "in the command-line overrides") from None
    _validate(cfg)
    OmegaConf.set_readonly(cfg, True)
    return cfg


def check_override(item: str) -> None:
    """Raise :class:`ConfigError` for a ``key=value`` override whose key was renamed or retired."""
    msg = renamed_key_error(item)
    if msg is not None:
        raise ConfigError(f"override {item!r}: {msg}")


def load_config(path: str | os.PathLike | None = None, overrides: list[str] | None = None) -> Config:
    """Load the schema defaults, then the YAML file, then ``key=value`` overrides.

    This is the Python API (OmegaConf dotlist overrides). ``train.py`` and ``eval.py``
    compose the same three layers with Hydra (see :mod:`rgbdpose.cli`), so that the command
    line also takes sweeps; both end in :func:`finalize_config`.

    Args:
        path: a YAML config file, or None for the schema defaults.
        overrides: dotted ``key=value`` strings, e.g. ``["methods=[mkl-f]", "seed=1"]``.

    Returns:
        The run's typed :class:`Config` (what :mod:`rgbdpose.experiment` takes).

    Raises:
        ConfigError: a missing file, an unknown key, a wrong type or a bad value, named.
    """
    schema = _schema()
    cfg = schema
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form key=value")
        check_override(item)
    # Merge the file and the overrides separately, so that an error names its true source.
    stages = []
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"config file {p} does not exist")
        stages.append((f"in {p}", lambda: OmegaConf.create(
            drop_retired(OmegaConf.to_container(OmegaConf.load(p), resolve=False), f"in {p}"))))
    if overrides:
        stages.append(("in the command-line overrides", lambda: OmegaConf.from_dotlist(list(overrides))))
    for where, load in stages:
        try:
            cfg = OmegaConf.merge(cfg, load())
        except OmegaConfBaseException as e:
            raise explain_config_error(e, where) from None
    return settings(finalize_config(cfg))


#: Name of the schema in Hydra's ConfigStore; the command line's primary config lists it first.
SCHEMA_NAME = "rgbdpose_schema"


def register_schema() -> None:
    """Register :class:`Config` in Hydra's ConfigStore as ``rgbdpose_schema``.

    Hydra then types every override against the dataclasses: a misspelt key or a value of
    the wrong type fails while composing, before any work.
    """
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name=SCHEMA_NAME, node=schema_of(Config))


def default_run_dir() -> Path:
    """``runs/<timestamp>``: the run folder when ``out`` is null (the parent folder for a sweep)."""
    return Path("runs") / time.strftime("%Y%m%d-%H%M%S")


def check_protocol(cfg: Config) -> None:
    """Training and test videos must not overlap (checked by train.py; eval.py may score any video)."""
    if set(cfg.data.train_videos) & set(cfg.data.test_videos):
        raise ConfigError(
            f"data.train_videos {list(cfg.data.train_videos)} and data.test_videos "
            f"{list(cfg.data.test_videos)} overlap"
        )


def settings(cfg: DictConfig) -> Config:
    """The run's typed config (each stage's frozen dataclass) from a finalized ``DictConfig``: built
    once, where the config is composed, and passed down from there."""
    return from_config(Config, cfg)


def to_container(config: Config) -> dict:
    """The config keys of a run config as plain types (tuples as lists), as OmegaConf would give them."""
    return OmegaConf.to_container(OmegaConf.structured(schema_instance(config)))


def to_yaml(config: Config) -> str:
    """The run config as YAML (``config.yaml`` of a run folder; loads back with :func:`load_config`)."""
    return OmegaConf.to_yaml(OmegaConf.structured(schema_instance(config)))
