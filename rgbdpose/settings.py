"""The machinery behind every stage's settings: one frozen dataclass per stage is the only schema.

Each stage declares its settings once, as a frozen dataclass in its own package
(:class:`rgbdpose.features.settings.FeatureSettings`,
:class:`rgbdpose.embedding.settings.EmbeddingSettings`,
:class:`rgbdpose.kernels.settings.KernelSettings`,
:class:`rgbdpose.regression.settings.RegressionSettings`, ...). A field's type gives its
allowed values (``Literal[...]`` for a choice), and :func:`setting` attaches a value check
(:func:`positive`, :func:`positive_or`, ...) to the fields a type cannot describe. From these
classes this module derives

* the check that runs when a stage's settings are built (:func:`validate`, called from each
  class's ``__post_init__``), whose errors name the configuration key;
* the OmegaConf/Hydra schema (:func:`schema_of`): the same fields and defaults, with
  ``Literal`` written as ``str`` (OmegaConf 2.3 does not type literals) and tuples as lists,
  so that an unknown key or a value of the wrong type is rejected while composing;
* the stage object from a composed config section (:func:`from_config`).

Fields marked ``setting(..., config=False)`` (a stage's seed, which the run's top-level
``seed`` sets) are left out of the schema and passed by the caller.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from dataclasses import MISSING, Field, field
from typing import Any, Callable, Literal, Optional, Union

from omegaconf import OmegaConf

__all__ = [
    "RETIRED_KEYS",
    "RENAMED_KEYS",
    "renamed_key_error",
    "drop_retired",
    "SettingsError",
    "setting",
    "positive",
    "positive_int",
    "optional_positive_int",
    "positive_or",
    "positive_list",
    "unit_interval",
    "validate",
    "choices",
    "schema_of",
    "schema_instance",
    "from_config",
    "to_dict",
]


class SettingsError(ValueError):
    """A stage setting has a value outside what it allows; the message names the key."""


Check = Callable[[Any], Optional[str]]


def setting(default: Any = MISSING, *, check: Check | None = None, config: bool = True,
            default_factory: Any = MISSING) -> Any:
    """A dataclass field with a value check (``check(value)`` returns a complaint or None).

    ``config=False`` keeps the field out of the configuration schema (the caller sets it).
    """
    metadata = {"check": check, "config": config}
    if default_factory is not MISSING:
        return field(default_factory=default_factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def positive(v: Any) -> str | None:
    return None if _is_number(v) and v > 0 else "must be > 0"


def positive_int(v: Any) -> str | None:
    return None if isinstance(v, int) and not isinstance(v, bool) and v > 0 else "must be a positive integer"


def optional_positive_int(v: Any) -> str | None:
    return None if v is None or positive_int(v) is None else "must be None or a positive integer"


def unit_interval(v: Any) -> str | None:
    return None if _is_number(v) and 0.0 <= v < 1.0 else "must be in [0, 1)"


def positive_or(word: str, integer: bool = False) -> Check:
    """A check for fields that take a positive number or one keyword (``"median"``, ``"auto"``)."""
    kind = "a positive integer" if integer else "a positive number"

    def check(v: Any) -> str | None:
        if v == word:
            return None
        ok = positive_int(v) is None if integer else positive(v) is None
        return None if ok else f"must be '{word}' or {kind}"

    return check


def positive_list(v: Any) -> str | None:
    vals = list(v) if isinstance(v, (list, tuple)) else None
    if not vals or any(positive(x) for x in vals):
        return "must be a non-empty list of positive numbers"
    return None


def _literal_choices(tp: Any) -> tuple | None:
    """The allowed values of ``Literal[...]`` or ``Optional[Literal[...]]``, else None."""
    if typing.get_origin(tp) is Literal:
        return typing.get_args(tp)
    if typing.get_origin(tp) is Union:  # Optional[Literal[...]]
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and typing.get_origin(args[0]) is Literal:
            return typing.get_args(args[0]) + (None,)
    return None


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict:
    return typing.get_type_hints(cls, include_extras=False)


def choices(cls: type, name: str) -> tuple:
    """The allowed values of field ``name`` of settings class ``cls`` (from its ``Literal``)."""
    found = _literal_choices(_hints(cls)[name])
    if found is None:
        raise KeyError(f"{cls.__name__}.{name} is not a choice")
    return found


def validate(obj: Any, section: str, name: Callable[[str], str] | None = None) -> None:
    """Check every field of a settings object: ``Literal`` membership and the fields' checks.

    ``name`` spells a field's key where it is not a configuration key (a command-line option:
    ``lambda f: "--" + f.replace("_", "-")``).

    Raises:
        SettingsError: the first bad field, named ``<section>.<field>`` (or ``name(field)``), with its value.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = name(f.name) if name is not None else (f"{section}.{f.name}" if section else f.name)
        allowed = _literal_choices(hints[f.name])
        if allowed is not None and value not in allowed:
            shown = ", ".join("null" if a is None else str(a) for a in allowed)
            raise SettingsError(f"{key}={value!r} is not one of {shown}")
        check = f.metadata.get("check")
        complaint = check(value) if check is not None else None
        if complaint:
            raise SettingsError(f"{key} {complaint}, got {value!r}")


def _schema_type(tp: Any) -> Any:
    """The OmegaConf-compatible annotation of a settings field."""
    if _literal_choices(tp) is not None:
        return Optional[str] if None in _literal_choices(tp) else str
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        return typing.List[args[0] if args else Any]
    if origin is Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return Optional[_schema_type(args[0])]
        return Any  # OmegaConf 2.3 types no unions: the field's check does
    if dataclasses.is_dataclass(tp):
        return schema_of(tp)
    return tp


def _schema_default(f: Field) -> Field:
    default = f.default_factory() if f.default_factory is not MISSING else f.default
    if dataclasses.is_dataclass(default):
        return field(default_factory=functools.partial(schema_instance, default))
    if isinstance(default, (tuple, list)):
        return field(default_factory=functools.partial(list, default))
    return field(default=default)


def schema_instance(value: Any) -> Any:
    """The schema instance of a settings object (its config fields, nested schemas too)."""
    schema = schema_of(type(value))
    kw = {}
    for f in dataclasses.fields(schema):
        v = getattr(value, f.name)
        kw[f.name] = schema_instance(v) if dataclasses.is_dataclass(v) else (list(v) if isinstance(v, tuple) else v)
    return schema(**kw)


@functools.lru_cache(maxsize=None)
def schema_of(cls: type) -> type:
    """A mutable dataclass with the config fields of settings class ``cls``, for OmegaConf.

    Nested settings classes become nested schemas; ``Literal`` fields become ``str`` and tuples
    lists (their values are checked by :func:`validate` when the stage object is built).
    """
    hints = _hints(cls)
    fields = [
        (f.name, _schema_type(hints[f.name]), _schema_default(f))
        for f in dataclasses.fields(cls) if f.metadata.get("config", True)
    ]
    schema = dataclasses.make_dataclass(cls.__name__, fields)
    schema.__doc__ = cls.__doc__
    schema.__qualname__ = f"{cls.__name__}Schema"
    return schema


def _from_plain(cls: type, values: dict) -> Any:
    hints = _hints(cls)
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name not in values:
            continue
        v, tp = values[f.name], hints[f.name]
        if dataclasses.is_dataclass(tp) and isinstance(v, dict):
            v = _from_plain(tp, v)
        elif isinstance(v, list) and typing.get_origin(tp) is tuple:
            v = tuple(v)
        kw[f.name] = v
    return cls(**kw)


def from_config(cls: type, node: Any, **extra: Any) -> Any:
    """The settings object of ``cls`` from a config section (an OmegaConf node or a dict), plus ``extra``."""
    if OmegaConf.is_config(node):
        node = OmegaConf.to_container(node, resolve=True)
    return _from_plain(cls, {**dict(node), **extra})


def to_dict(obj: Any) -> dict:
    """Plain-type fields of a settings object (tuples as lists), e.g. for a cache key or a checkpoint."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple):
            return [plain(x) for x in v]
        return v

    return plain(obj)


#: Keys retired from the configuration (2026-12-22), each with the one value a run could still
#: mean by it (None: any value, the key had no effect): ``regression.fold_embedding`` (folds are
#: always embedded like the test), ``regression.learned.optimizer`` (learned MKL's inner optimiser
#: is L-BFGS) and ``regression.learned.lr`` (L-BFGS takes no learning rate). A run folder written
#: before then still loads: such a key holding that value is dropped; another value is an error.
RETIRED_KEYS: dict[str, Any] = {"regression.fold_embedding": "refit", "regression.learned.optimizer": "lbfgs",
                                "regression.learned.lr": None}


#: Keys renamed on 2026-12-22 (issue 32: names that say what they are), old -> new. A file or a
#: saved model that uses an old name loads under the new one; the command line says the new name.
RENAMED_KEYS: dict[str, str] = {
    "embedding.sigma_x": "embedding.spatial_bandwidth",
    "embedding.sigma_f": "embedding.feature_bandwidth",
    "features.gb_alpha": "features.gb_blur_slope",
    "features.gb_beta": "features.gb_blur_base",
    "regression.select": "regression.tuning",
    "regression.bracket": "regression.widen_at_edges",
    "data.root_required": "data.require_root",
}


def renamed_key_error(override: str) -> str | None:
    """The message for a command-line override ``key=value`` that uses a renamed or retired key, else None."""
    key = override.split("=", 1)[0].lstrip("+~")
    if key in RENAMED_KEYS:
        return f"{key} was renamed to {RENAMED_KEYS[key]} (2026-12-22): use {RENAMED_KEYS[key]}=..."
    if key in RETIRED_KEYS:
        keep = RETIRED_KEYS[key]
        return f"{key} was retired" + (f" (only {keep!r} remains, now always on)" if keep is not None else "") + ": remove it"
    return None


def drop_retired(node: dict, where: str, prefix: str = "") -> dict:
    """A copy of a plain config dict without its retired keys and with renamed keys under their new
    names (``prefix``: the dict's own dotted path).

    Example:
        >>> drop_retired({"regression": {"fold_embedding": "refit", "alpha": 0.1}}, "in run.yaml")
        {'regression': {'alpha': 0.1}}
        >>> drop_retired({"regression": {"select": "grid"}}, "in run.yaml")
        {'regression': {'tuning': 'grid'}}
    """
    out = {}
    for k, v in (node or {}).items():
        key = f"{prefix}{k}"
        if key in RENAMED_KEYS:
            k = RENAMED_KEYS[key].rsplit(".", 1)[-1]  # renames stay within their section
            if k in (node or {}):
                raise SettingsError(f"{key} and its new name {RENAMED_KEYS[key]} both appear {where}: keep the new one")
        if isinstance(v, dict):
            out[k] = drop_retired(v, where, key + ".")
        elif key in RETIRED_KEYS:
            keep = RETIRED_KEYS[key]
            if keep is not None and v != keep:
                raise SettingsError(f"{key}={v} {where}: this key was retired (only {keep!r} remains, now always on); "
                                  f"remove it")
        else:
            out[k] = v
    return out
