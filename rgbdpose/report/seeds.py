"""How the configs of compared runs differ: the changed settings, and the spread over seeds.

:func:`changed_settings` gives the settings that differ between the runs (the columns of
:mod:`rgbdpose.report.compare`'s table). A sweep such as
``python train.py -m seed=0,1,2 methods=[mkl-learned]`` gives runs whose configs are the same
apart from ``seed`` (and the keys that never change a result: the run's folder ``out``,
``progress``, ``data.cache_dir``). Such runs form a *seed group*; for each group and method
:func:`seed_spread` gives the number of runs, the mean, the sample standard deviation
(``ddof=1``), the minimum and the maximum of the method's mean pose accuracy (the ``mean`` of
each run's ``metrics.json``). Runs that differ in any other setting are in different groups,
and a group of one run has no spread. The comparison adds the groups to its result
(``"seeds"``), to ``compare.md`` (the "Across seeds" table) and writes them to
``compare_seeds.csv``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["SEED_KEY", "flatten_config", "changed_settings", "seed_groups", "seed_spread", "format_seeds_markdown",
           "format_seeds_csv"]

#: Config keys that differ between any two runs without changing what they measure (every
#: cached stage is keyed by its settings, so the cache folder does not change a result).
IGNORED_KEYS = ("out", "progress", "data.cache_dir")

#: The config key whose value alone may differ within a seed group.
SEED_KEY = "seed"

#: The statistics of each method in a seed group, in table order.
SPREAD_FIELDS = ("n", "mean", "std", "min", "max")


def _flatten(d: Mapping, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def flatten_config(config: Mapping) -> dict:
    """A nested config as ``{dotted key: value}``."""
    return _flatten(config)


def _comparable(config: Mapping) -> dict:
    """The config as ``{dotted key: value}``, without the keys that never change a result."""
    return {k: v for k, v in _flatten(config).items() if k not in IGNORED_KEYS}


def changed_settings(configs: Sequence[Mapping]) -> dict[str, list]:
    """Dotted config keys whose values differ between the runs -> the value of each run.

    A key missing from a run's config (an older run) counts as the value ``None``.
    """
    flat = [_comparable(c) for c in configs]
    keys = sorted({k for f in flat for k in f})
    return {k: [f.get(k) for f in flat] for k in keys if len({repr(f.get(k)) for f in flat}) > 1}


def seed_groups(configs: Sequence[Mapping], key: str = SEED_KEY, min_size: int = 2) -> list[list[int]]:
    """Indices of the runs that share every setting but ``key``: one list per group of ``min_size`` or more runs.

    Args:
        configs: each run's config (nested dicts, as in ``config.yaml``).
        key: the dotted config key that may differ within a group (``seed``, or the render seed
            ``data.turntable.seed`` of a panel).
        min_size: the smallest group returned.

    Returns:
        The groups in the order of their first run, each in the order of the runs.
    """
    groups: dict[str, list[int]] = {}
    for i, config in enumerate(configs):
        rest = repr(sorted((k, repr(v)) for k, v in _comparable(config).items() if k != key))
        groups.setdefault(rest, []).append(i)
    return [g for g in groups.values() if len(g) >= min_size]


def _stats(values: Sequence[float]) -> dict:
    v = np.asarray(values, dtype=float)
    return {"n": int(v.size), "mean": float(v.mean()), "std": float(v.std(ddof=1)),
            "min": float(v.min()), "max": float(v.max())}


def seed_spread(runs: Sequence, groups: Sequence[Sequence[int]], settings: Mapping[str, Sequence],
                methods: Sequence[str]) -> list[dict]:
    """Per seed group and method, the spread of the runs' mean accuracy.

    Args:
        runs: the compared runs (:class:`rgbdpose.report.compare.Run`: ``name``, ``config``, ``metrics``).
        groups: run indices per group, as :func:`seed_groups` gives them.
        settings: the settings that differ between all the runs (dotted key -> value per run);
            each group is labelled with its values of these, ``seed`` left out.
        methods: method keys in table order; a method with a mean in fewer than two runs of a group
            is left out of that group.

    Returns:
        ``[{"runs": [names], "seeds": [seeds], "settings": {key: value}, "methods": {m: {"n",
        "mean", "std", "min", "max"}}}]``, one entry per group.
    """
    out = []
    for g in groups:
        members = [runs[i] for i in g]
        per = {}
        for m in methods:
            values = [r.metrics["methods"][m]["mean"] for r in members
                      if r.metrics["methods"].get(m, {}).get("mean") is not None]
            if len(values) > 1:
                per[m] = _stats(values)
        out.append({"runs": [r.name for r in members], "seeds": [r.config.get(SEED_KEY) for r in members],
                    "settings": {k: v[g[0]] for k, v in settings.items() if k != SEED_KEY}, "methods": per})
    return out


def _setting_keys(groups: Sequence[Mapping]) -> list[str]:
    return list(groups[0]["settings"]) if groups else []


def _group_rows(groups: Sequence[Mapping]):
    """(runs, seeds, setting values, method, stats) per group and method."""
    for grp in groups:
        runs, seeds = ", ".join(grp["runs"]), ", ".join(str(s) for s in grp["seeds"])
        for m, s in grp["methods"].items():
            yield runs, seeds, ["null" if v is None else str(v) for v in grp["settings"].values()], m, s


def format_seeds_markdown(groups: Sequence[Mapping], digits: int = 2) -> str:
    """The "Across seeds" table: one row per seed group and method (empty string without groups)."""
    if not groups:
        return ""
    keys = _setting_keys(groups)
    head = ["runs", "seeds", *keys, "method", *SPREAD_FIELDS]
    lines = ["### Across seeds", "", "| " + " | ".join(head) + " |",
             "|" + "|".join([" --- "] * (3 + len(keys)) + [" ---: "] * len(SPREAD_FIELDS)) + "|"]
    for runs, seeds, values, m, s in _group_rows(groups):
        cells = [runs, seeds, *values, m, str(s["n"]), *(f"{s[f]:.{digits}f}" for f in SPREAD_FIELDS[1:])]
        lines.append("| " + " | ".join(cells) + " |")
    legend = ("\n*Runs whose configs differ only in `seed`: per method, the number of runs, the mean, the "
              "sample standard deviation (n − 1), the minimum and the maximum of their mean accuracy "
              "(metrics.json), in %.*\n")
    return "\n".join(lines) + "\n" + legend


def format_seeds_csv(groups: Sequence[Mapping]) -> str:
    """The seed groups as CSV (``compare_seeds.csv``): one row per group and method; only a header without groups."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["runs", "seeds", *_setting_keys(groups), "method", *SPREAD_FIELDS])
    for runs, seeds, values, m, s in _group_rows(groups):
        w.writerow([runs, seeds, *values, m, s["n"], *(repr(s[f]) for f in SPREAD_FIELDS[1:])])
    return buf.getvalue()
