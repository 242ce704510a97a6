"""The store and checkpoint of the kernel stage (:class:`rgbdpose.kernels.stage.ImageKernels`).

A *store* keeps every raw visual kernel a stage has computed, so that a later run on the same
coordinates skips their passes (a :class:`rgbdpose.cache.StageCache` value); a *state* keeps what
prediction needs (coordinates, bandwidths, diagonals), saved with a model.
"""

from __future__ import annotations

import torch

from rgbdpose.kernels.random_features import rff_mean_map
from rgbdpose.kernels.settings import KernelSettings
from rgbdpose.settings import from_config

__all__ = ["STORE_VERSION", "StageStore"]

#: The format of :meth:`StageStore.store` (bumped when it, or the values it holds, change).
STORE_VERSION = 1


class StageStore:
    """What :class:`rgbdpose.kernels.stage.ImageKernels` keeps between runs and in a checkpoint."""

    def store(self) -> dict:
        """Every raw visual kernel this stage has computed, to skip their passes next time.

        The training kernels and their diagonals by scale, the bandwidth slopes ``S`` of the
        scales a gradient asked for, and the test rows of the last feature set :meth:`test` saw
        (with its image paths), all in the coordinates' dtype, in which they were computed (so
        the round trip is exact). Plain types and tensors: a :class:`rgbdpose.cache.StageCache`
        value. G is not kept: it is one exponential of kept distances at any scale.
        """
        if self.settings.set_kernel != "exact" or getattr(self, "_Y", None) is None:
            raise ValueError("only a training kernel stage of the exact set kernel has a store")
        dt = self._Y.dtype
        pack = lambda t: t.detach().to(dt).cpu()  # noqa: E731

        def rows_of(rows: dict, slopes: dict) -> dict:
            return {"rows": [[x, pack(k), pack(d)] for x, (k, d) in sorted(rows.items())],
                    "slopes": [[x, pack(k), pack(sl)] for x, (k, sl) in sorted(slopes.items())]}

        out = {"version": STORE_VERSION, "n": int(self._Y.shape[0]), "sigma_rgb": self.sigma_rgb,
               "train": rows_of({x: v for x, v in self._rgb.items() if v[0] is not None}, self._slope)}
        if self._memo is not None:
            features, rows, _, _, slopes = self._memo
            out["test"] = dict(rows_of(rows, slopes), paths=list(features.paths), m=len(features.paths))
        return out

    def _restore(self, store: dict) -> None:
        """Seed the kernels from a :meth:`store` of this stage's coordinates (checked by its size and
        median-heuristic bandwidth; a store that does not match is ignored)."""
        n = int(self._Y.shape[0])
        if (store.get("version") != STORE_VERSION or store.get("n") != n or store.get("sigma_rgb") != self.sigma_rgb
                or self.settings.set_kernel != "exact"):
            return
        dev = self._Y.device
        for x, k, d in store["train"]["rows"]:
            self._rgb[float(x)] = (k.to(dev).double(), d.to(dev).double())
        for x, k, sl in store["train"]["slopes"]:
            self._slope[float(x)] = (k.to(dev), sl.to(dev))
        self._stored_test = store.get("test")

    def _stored_rows(self, features, dev) -> tuple[dict, dict]:
        """The stored test rows and slopes of ``features`` when the loaded store holds these images."""
        st = self._stored_test
        if st is None or st["m"] != len(features.paths) or st["paths"] != list(features.paths):
            return {}, {}
        rows = {float(x): (k.to(dev).double(), d.to(dev).double()) for x, k, d in st["rows"]}
        slopes = {float(x): (k.to(dev), sl.to(dev)) for x, k, sl in st["slopes"]}
        return rows, slopes

    def to_state(self) -> dict:
        """What prediction needs (no training kernel): coordinates, bandwidths, diagonals; plain types."""
        scales = sorted(self._rgb)
        state = {
            "settings": self.settings.to_dict(),
            "sigma_rgb": self.sigma_rgb,
            "sigma_depth": self.sigma_depth,
            "train_valid": self.train_valid.cpu(),
            "rgb_scales": scales,
            "diag_K": torch.stack([self._rgb[x][1] for x in scales]).cpu(),
        }
        # the coordinates only when the embedding cannot give them back (it is saved beside this)
        if self.settings.train_rows == "out-of-sample":
            state["Y"] = self._Y.cpu()
        if self.settings.train_rows != "in-sample" or self.settings.depth_features != "embedding":
            state["Z"] = self._Z.cpu()
        if self.settings.normalize == "center" and all(self._rgb[x][0] is not None for x in scales):
            state["raw_K"] = torch.stack([self._rgb[x][0] for x in scales]).cpu()
            state["sq_dist_Z"] = self.sq_dist_Z.cpu()
        return state

    def _load(self, state: dict) -> None:
        self.sigma_rgb = float(state["sigma_rgb"])
        self.sigma_depth = float(state["sigma_depth"])
        Y, Z = self.embedding.train_embeddings()
        self._Y, self._Z = state.get("Y", Y), state.get("Z", Z)
        # states before on-demand scales stored the diagonals at the settings' nodes
        scales = state.get("rgb_scales", list(self.settings.nodes("rgb")))
        raw = state.get("raw_K")
        for j, x in enumerate(scales):
            self._rgb[float(x)] = (None if raw is None else raw[j], state["diag_K"][j])
        self.sq_dist_Z = state.get("sq_dist_Z")
        if self.settings.set_kernel == "rff":
            self._rff_frequencies(self._Y)
            self.mean_map = rff_mean_map(self._Y, self.train_valid, self.frequencies)

    @classmethod
    def from_state(cls, state: dict, embedding):  # -> ImageKernels (or the subclass it is called on)
        return cls(embedding, None, from_config(KernelSettings, state["settings"]), _state=state)
