"""The stage cache and atomic writes that resumed runs rely on."""

import os

import pytest
import torch

from rgbdpose.atomic import atomic_write, write_json
from rgbdpose.cache import StageCache, cache_key


def test_key_depends_on_settings_and_version(tmp_path):
    a = StageCache(tmp_path, "features", "v1")
    b = StageCache(tmp_path, "features", "v2")
    d1, d2 = {"n_keypoints": 45}, {"n_keypoints": 44}
    assert a.path("cup", d1) != a.path("cup", d2)  # other settings: other file
    assert a.path("cup", d1) != b.path("cup", d1)  # other code version: other file
    assert a.path("cup", d1) == StageCache(tmp_path, "features", "v1").path("cup", dict(d1))
    assert cache_key({"x": 1, "y": 2}) == cache_key({"y": 2, "x": 1})


def test_get_or_compute_reuses_and_recovers_from_damage(tmp_path):
    cache = StageCache(tmp_path, "emb", "v1")
    calls = []

    def compute():
        calls.append(1)
        return {"y": torch.arange(3.0)}

    v1, reused1 = cache.get_or_compute("g", {"s": 1}, compute)
    v2, reused2 = cache.get_or_compute("g", {"s": 1}, compute)
    assert (reused1, reused2) == (False, True) and len(calls) == 1
    assert torch.equal(v1["y"], v2["y"])
    cache.path("g", {"s": 1}).write_bytes(b"truncated")  # a damaged file is recomputed
    v3, reused3 = cache.get_or_compute("g", {"s": 1}, compute)
    assert reused3 is False and len(calls) == 2 and torch.equal(v3["y"], v1["y"])
    none = StageCache(None, "emb", "v1")  # caching off
    none.get_or_compute("g", {"s": 1}, compute)
    none.get_or_compute("g", {"s": 1}, compute)
    assert len(calls) == 4


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    path = tmp_path / "m.json"
    write_json(path, {"a": 1})

    def broken(tmp):
        with open(tmp, "w") as f:
            f.write('{"a": ')  # half written, then the process "dies"
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, broken)
    assert path.read_text().strip().startswith('{\n  "a": 1')
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]  # no temp file left
    assert os.access(path, os.R_OK)
