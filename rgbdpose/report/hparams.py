"""The HParams tab's pieces: a run's metrics flattened to numbers, and the plugin's summaries."""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import torch
from torch.utils.tensorboard.summary import hparams as _hparams_summary

from .table import load_metrics

__all__ = ["flatten_metrics", "hparams_summaries"]


def flatten_metrics(metrics: Mapping[str, Any], prefix: str = "metrics") -> dict[str, float]:
    """``metrics.json`` dict -> flat ``{"<prefix>/<method>/<stat>": value}`` of finite floats."""
    metrics = load_metrics(metrics)
    flat: dict[str, float] = {}
    for m, s in metrics["methods"].items():
        pairs = [("median", s["median"]), ("mean", s["mean"]), ("std", s["std_over_categories"])]
        sym = s.get("symmetry_aware") or {}
        pairs += [(f"symmetry_aware_{k}", sym[k]) for k in ("median", "mean") if k in sym]
        for stat, v in pairs:
            if v is not None and math.isfinite(float(v)):
                flat[f"{prefix}/{m}/{stat}"] = float(v)
    return flat


def _hparam_value(v: Any) -> int | float | str | bool:
    # The hparams plugin takes only bool, number and string values.
    if isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, torch.Tensor) and v.numel() == 1:
        return v.item()
    return str(v)


def _retype(exp, ssi, differs: set[str], bools: set[str]) -> None:
    """Set ``differs`` on those hparams of an experiment summary, and make the ``bools`` booleans
    (torch's summary writes a bool as the number 0 or 1), in place."""
    from tensorboard.plugins.hparams import api_pb2, plugin_data_pb2

    value = exp.value[0]
    data = plugin_data_pb2.HParamsPluginData.FromString(value.metadata.plugin_data.content)
    for info in data.experiment.hparam_infos:
        info.differs = info.differs or info.name in differs
        if info.name in bools:
            info.type = api_pb2.DATA_TYPE_BOOL
    value.metadata.plugin_data.content = data.SerializeToString()
    value = ssi.value[0]
    data = plugin_data_pb2.HParamsPluginData.FromString(value.metadata.plugin_data.content)
    for name in bools:
        data.session_start_info.hparams[name].bool_value = bool(data.session_start_info.hparams[name].number_value)
    value.metadata.plugin_data.content = data.SerializeToString()


def hparams_summaries(hparams: Mapping[str, Any], metrics: Mapping[str, Any], columns: Sequence[str] = (),
                      differs: Sequence[str] = ()) -> tuple[dict[str, float], tuple]:
    """The flat metric dict and the three hparams-plugin summaries (experiment, session start, session
    end) of one run; arguments as :meth:`rgbdpose.report.tensorboard.TensorBoardLogger.log_hparams`."""
    if not isinstance(hparams, Mapping) or not hparams:
        raise TypeError(f"expected hparams as a non-empty dict, got {hparams!r}")
    if not isinstance(metrics, Mapping):
        raise TypeError(f"expected metrics as a dict, got {type(metrics).__name__}")
    if "methods" in metrics:
        flat = flatten_metrics(metrics, prefix="hparam")
    else:
        flat = {}
        for k, v in metrics.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TypeError(f"expected metric {k!r} as a number, got {type(v).__name__}")
            flat[str(k)] = float(v)
    if not flat:
        raise ValueError("expected at least one finite metric for the hparams table, got none")
    hp = {str(k): _hparam_value(v) for k, v in hparams.items()}
    # the experiment summary lists the columns; the values are the scalars written below
    exp, ssi, sei = _hparams_summary(hp, {**dict.fromkeys(columns, 0.0), **flat})
    unknown = set(differs) - set(hp)
    if unknown:
        raise ValueError(f"expected differs among the hparams, got {sorted(unknown)}")
    _retype(exp, ssi, set(differs), {k for k, v in hp.items() if isinstance(v, bool)})
    return flat, (exp, ssi, sei)
