"""docs/config.md is what rgbdpose.config_reference generates from the settings dataclasses."""

import dataclasses
from pathlib import Path

from omegaconf import OmegaConf

from rgbdpose.config import Config, load_config, to_container
from rgbdpose.config_reference import PAGE, config_rows, field_comments, render_reference


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_page_is_current():
    assert PAGE.read_text() == render_reference(), "docs/config.md is stale: run python -m rgbdpose.config_reference --write"


def test_rows_are_exactly_the_configuration_keys_with_their_defaults():
    composed = _flat(to_container(load_config(None)))
    rows = {r["key"]: r for r in config_rows()}
    assert set(rows) == set(composed)
    for key, value in composed.items():
        shown = rows[key]["default"]
        if isinstance(value, bool):
            assert shown == str(value).lower(), key
        elif value is None:
            assert shown == "null", key
        elif isinstance(value, (int, str)):
            assert shown == str(value), key
    assert all(r["meaning"] for r in rows.values()), [k for k, r in rows.items() if not r["meaning"]]


def test_comments_are_read_from_the_field_above_and_from_docstrings():
    @dataclasses.dataclass
    class A:
        """Doc.

        Attributes:
            b: the second one.
        """

        #: The first
        #: of two lines.
        a: int = 1
        b: int = 2
        c: int = 3

    got = field_comments(A)
    assert got == {"a": "The first of two lines.", "b": "the second one."}
