"""A disk cache for expensive stage results, keyed by the settings and code version.

Each stage (features, embeddings, kernels) stores one file per key. The key is a hash of a JSON
description of everything the result depends on, including the stage's ``version`` string,
which is bumped whenever the stage's code changes its output. A cache made by different
settings or code is therefore never reused.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable

import torch

from rgbdpose.atomic import torch_save

__all__ = ["cache_key", "StageCache"]


def cache_key(description: Any) -> str:
    """A short stable hash of a JSON-serialisable description."""
    blob = json.dumps(description, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


class StageCache:
    """Files ``<root>/<stage>/<name>-<key>.pt``, written atomically.

    Args:
        root: the cache folder, or None to disable caching.
        stage: the stage's name, e.g. ``"features"``.
        version: the stage's code version, part of every key.
    """

    def __init__(self, root: str | os.PathLike | None, stage: str, version: str):
        self.root = None if root is None else Path(root) / stage
        self.stage = stage
        self.version = version

    def path(self, name: str, description: Any) -> Path | None:
        if self.root is None:
            return None
        key = cache_key({"stage": self.stage, "version": self.version, "what": description})
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
        return self.root / f"{safe}-{key}.pt"

    def load(self, name: str, description: Any) -> Any | None:
        """The cached value, or None (no cache, no file, or a damaged file, which is removed)."""
        path = self.path(name, description)
        if path is not None and path.is_file():
            try:
                return torch.load(path, weights_only=True, map_location="cpu")
            except Exception:  # a damaged cache file is recomputed, never trusted
                path.unlink(missing_ok=True)
        return None

    def save(self, name: str, description: Any, value: Any) -> None:
        """Store ``value`` (atomically; replaces an older value of the key)."""
        path = self.path(name, description)
        if path is not None:
            torch_save(path, value)

    def get_or_compute(self, name: str, description: Any, compute: Callable[[], Any]) -> tuple[Any, bool]:
        """Return ``(value, reused)``: the cached value, or ``compute()`` stored for next time."""
        value = self.load(name, description)
        if value is not None:
            return value, True
        value = compute()
        self.save(name, description, value)
        return value, False
