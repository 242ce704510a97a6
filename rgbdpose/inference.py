"""Predict the yaw of new RGB-D crops with a trained run: ``PoseModel.load(run, category).predict(...)``.

A finished ``train.py`` run holds one model per category (``RUN/models/<category>.pt``) and the
configuration that made it (``RUN/config.yaml``). :class:`PoseModel` loads one category's model
and predicts from crops as the RGB-D Object dataset stores them: an RGB crop, its depth crop
(millimetres, 0 = missing) and its object mask. A crop is letterboxed, described and embedded
exactly as a test image of the run was, so predicting a run's own test frames gives its
``predictions.csv`` (a test checks this)::

    from rgbdpose.inference import PoseModel, read_crop

    model = PoseModel.load("runs/2026-12-22_10-00-00", "coffee_mug")
    rgb, depth, mask = read_crop("data/coffee_mug/coffee_mug_1/coffee_mug_1_2_1")   # the file stem
    model.predict(rgb, depth, mask)          # {"dHOG": 151.2, "gsGB": 349.0, "MKL-F": 348.1, ...}
    model.predict_batch([(rgb, depth, mask), ...])   # {"MKL-F": array([...]), ...}

The command line is ``python predict.py`` / ``rgbdpose-predict`` (:mod:`rgbdpose.cli.predict`).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from rgbdpose.config import load_config
from rgbdpose.data.collate import collate
from rgbdpose.data.layout import DatasetError, FrameRecord, load_frame
from rgbdpose.embedding.category import CategoryEmbedding
from rgbdpose.errors import ExperimentError
from rgbdpose.experiment.artifacts import load_checkpoint
from rgbdpose.features.descriptors import FeatureSet, compute_features
from rgbdpose.kernels.stage import ImageKernels
from rgbdpose.regression.registry import spec
from rgbdpose.regression.pose import PoseRegressor

__all__ = ["PoseModel", "read_crop", "crop_stem"]

_SUFFIXES = ("_crop.png", "_depthcrop.png", "_maskcrop.png")


def crop_stem(path: str | os.PathLike) -> str:
    """The frame stem of a crop file (``..._crop.png``, ``..._depthcrop.png`` or ``..._maskcrop.png``) or a stem."""
    s = str(path)
    for suf in _SUFFIXES:
        if s.endswith(suf):
            return s[: -len(suf)]
    return s


def read_crop(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One frame's crops from disk, as the dataset stores them.

    Args:
        path: the frame's stem (``<dir>/<instance>_<video>_<frame>``) or any of its crop files.

    Returns:
        rgb uint8 (H, W, 3), depth uint16 (H, W) in mm, mask bool (H, W) (``depth > 0`` when the
        frame has no ``maskcrop.png``).

    Raises:
        DatasetError: a missing or undecodable file, named.
    """
    stem = crop_stem(path)
    if not os.path.isfile(stem + "_crop.png"):
        raise DatasetError(f"{stem}_crop.png: file is missing (expected a frame stem or a *_crop.png file)")
    rec = FrameRecord("", "", 0, 0, float("nan"), (1, 1), stem, os.path.isfile(stem + "_maskcrop.png"))
    arr = load_frame(rec)
    return arr["rgb"], arr["depth"], arr["mask"]


def _sample(rgb, depth, mask) -> dict:
    """A dataset-style sample from arrays: rgb (H, W, 3) uint8 or (3, H, W) float in [0, 1], depth
    (H, W) uint16 mm or float metres, mask (H, W) bool, or ``"depth"`` for depth > 0 (None: the
    same, with a warning: the mask changes the answer, so leaving it out should be a choice)."""
    rgb_t = torch.as_tensor(np.array(rgb))  # a copy: the caller's array stays untouched
    if rgb_t.dim() == 3 and rgb_t.shape[-1] == 3 and rgb_t.shape[0] != 3:
        rgb_t = rgb_t.permute(2, 0, 1)
    if rgb_t.dim() != 3 or rgb_t.shape[0] != 3:
        raise ValueError(f"expected rgb of shape (H, W, 3) or (3, H, W), got {tuple(rgb_t.shape)}")
    rgb_t = rgb_t.float().div(255.0) if not rgb_t.is_floating_point() else rgb_t.float()
    d = np.asarray(depth)
    if d.ndim != 2 or d.shape != tuple(rgb_t.shape[1:]):
        raise ValueError(f"expected depth of shape {tuple(rgb_t.shape[1:])} (H, W), got {d.shape}")
    # integer depth is millimetres (the dataset's PNGs); float depth is metres
    depth_t = torch.from_numpy(d.astype(np.float32) / 1000.0 if not np.issubdtype(d.dtype, np.floating)
                               else d.astype(np.float32))[None]
    if mask is None:  # the answer depends on the mask (a frame's yaw moved by 15° without one): say so
        warnings.warn("no object mask given: using depth > 0 as the mask, which can change the prediction; pass "
                      "the frame's mask, or mask='depth' to choose depth > 0 without this warning",
                      UserWarning, stacklevel=4)
        mask = "depth"
    if isinstance(mask, str):
        if mask != "depth":
            raise ValueError(f"expected mask as an (H, W) array or 'depth' (depth > 0), got {mask!r}")
        m = d > 0
    else:
        m = np.asarray(mask).astype(bool)
    if m.shape != d.shape:
        raise ValueError(f"expected mask of shape {d.shape} (H, W), got {m.shape}")
    return {"rgb": rgb_t, "depth": depth_t, "mask": torch.from_numpy(m)[None], "pose": float("nan"), "category": "",
            "instance": "", "video": 0, "frame": 0, "loc": (1, 1), "path": ""}


class PoseModel:
    """One category's trained pose regressors (every method of the run), ready to predict.

    Use :meth:`load`; ``methods`` lists the result keys it predicts (``"MKL-F"``, ...).
    """

    def __init__(self, config, checkpoint: dict, group: str, device: str = "cpu") -> None:
        self.config = config
        self.group = group
        self.device = torch.device(device)
        emb = checkpoint.get("embedding")
        self._embedding = None if emb is None else CategoryEmbedding.from_state(emb)
        self._kernels = ImageKernels.from_state(checkpoint["kernels"], self._embedding)
        self._regressors: dict[str, PoseRegressor] = {}
        self._cnn: dict[str, dict] = {}
        for name, state in checkpoint["methods"].items():
            key = spec(name).key
            if spec(name).regressor.name == "cnn":
                self._cnn[key] = state
            else:
                self._regressors[key] = PoseRegressor.from_state(state)
        self.methods = [*self._regressors, *self._cnn]

    @classmethod
    def load(cls, run: str | os.PathLike, category: str, device: str = "cpu") -> "PoseModel":
        """The model of ``category`` (a group name: a category, or an instance for per-instance runs) in ``run``."""
        run = Path(run)
        cfg_path, model_dir = run / "config.yaml", run / "models"
        if not run.exists():
            raise ExperimentError(f"run folder {run} does not exist")
        if not cfg_path.is_file() or not model_dir.is_dir():
            raise ExperimentError(f"{run} is not a finished train.py run (it needs config.yaml and models/)")
        path = model_dir / f"{category}.pt"
        if not path.is_file():
            have = sorted(p.stem for p in model_dir.glob("*.pt"))
            raise ExperimentError(f"{run} has no model for {category!r}; it has {', '.join(have) or 'none'}")
        return cls(load_config(cfg_path), load_checkpoint(path), category, device)

    def predict_batch(self, frames: Sequence[tuple]) -> dict[str, np.ndarray]:
        """Yaw in degrees, [0, 360), of each ``(rgb, depth, mask)`` frame, per method: ``{key: (B,) array}``."""
        if len(frames) == 0:
            raise ValueError("predict_batch got no frames")
        samples = [_sample(*f) for f in frames]
        cfg = self.config
        size = (cfg.data.crop_size, cfg.data.crop_size)
        feats = []
        for i in range(0, len(samples), cfg.features.batch_size):
            batch = collate(samples[i : i + cfg.features.batch_size], size=size)
            for k in ("rgb", "depth", "mask"):
                batch[k] = batch[k].to(self.device)
            feats.append(compute_features(batch, cfg.features).to("cpu"))
        test = FeatureSet.cat(feats)
        out = {key: np.asarray(reg.predict(test, self._kernels), dtype=np.float64) % 360.0
               for key, reg in self._regressors.items()}
        if self._cnn:
            from rgbdpose.baselines import from_state, predict_cnn, prepare_rgbd

            b = collate(samples, size=size)
            planes = prepare_rgbd(b["rgb"], b["depth"], b["mask"], size=cfg.cnn.input_size)
            for key, state in self._cnn.items():
                out[key] = np.asarray(predict_cnn(from_state(state), planes, device=str(self.device))) % 360.0
        return out

    def resolve_methods(self, names: Sequence[str]) -> list[str]:
        """Result keys of ``names`` given as keys (``MKL-F``), in any case (``mkl-f``), or as the
        config spells them (``mkl-f``, ``gsgb``); an unknown name raises naming what the run has."""
        by_lower = {k.lower(): k for k in self.methods}
        out, unknown = [], []
        for name in names:
            key = name if name in self.methods else by_lower.get(name.strip().lower())
            if key is None:
                try:
                    key = spec(name.strip().lower()).key
                except KeyError:
                    key = None
                key = key if key in self.methods else None
            (out if key else unknown).append(key or name)
        if unknown:
            raise ExperimentError(f"--methods: {', '.join(unknown)} not in the run (it has {', '.join(self.methods)})")
        return out

    def predict(self, rgb, depth, mask=None) -> dict[str, float]:
        """Yaw in degrees of one frame, per method: ``{key: float}``. ``mask``: the frame's (H, W)
        object mask, or ``"depth"`` for depth > 0 (None does the same with a warning)."""
        return {k: float(v[0]) for k, v in self.predict_batch([(rgb, depth, mask)]).items()}
