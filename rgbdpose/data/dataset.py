"""The RGB-D Object dataset (or the rendered turntable set) as a torch map-style dataset.

The index scan reads only names and the small text files (:mod:`rgbdpose.data.layout`);
pixels are decoded lazily in ``__getitem__``. See docs/data.md.
"""

from __future__ import annotations

import logging
import os
import re
import warnings
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import torch

from .layout import (
    KINDS,
    STEM,
    DatasetError,
    DatasetWarning,
    FrameRecord,
    load_frame,
    load_symmetry,
    read_loc,
    read_pose,
)

# The layout's names are re-exported, so that this module names the whole reader.
__all__ = ["RGBDObjectDataset", "FrameRecord", "DatasetError", "DatasetWarning", "load_symmetry", "KINDS"]

logger = logging.getLogger("rgbdpose.data")


class RGBDObjectDataset(torch.utils.data.Dataset):
    """The RGB-D Object dataset (or the rendered turntable set) as a map-style dataset.

    Args:
        root: dataset root holding one folder per category.
        categories: category names to use (default: every category folder).
        videos: video numbers to keep (the real data has 1, 2, 4).
        frame_step: keep every ``frame_step``-th annotated frame of each video,
            counting in frame-number order from the first annotated frame. With
            the real data's annotations on frames 1, 6, 11, …, ``frame_step=1``
            keeps them all and ``frame_step=2`` keeps 1, 11, 21, ….
        skip_bad: skip frames that fail a check (one warning each; counted in
            ``n_skipped_bad``) instead of raising :class:`DatasetError`. The index
            scan checks names and text files; call :meth:`validate` to also
            decode every frame once and drop those that fail.
        require_pose: keep only frames with a ``pose.txt`` (the rest are counted in
            ``n_skipped_no_pose``). With ``False`` such frames get ``pose = nan``.

    A sample (``ds[i]``) is a dict: ``rgb`` float32 (3, H, W) in [0, 1],
    ``depth`` float32 (1, H, W) metres (0 = missing), ``mask`` bool (1, H, W),
    ``pose`` float degrees in [0, 360), ``category``, ``instance`` (str),
    ``video``, ``frame`` (int), ``loc`` (x, y) ints, ``path`` (file stem).
    If ``maskcrop.png`` is absent the mask is ``depth > 0`` (warned once).

    Example (on a rendered set of two views per video):
        >>> import tempfile
        >>> from rgbdpose.data import TurntableSettings, ensure_turntable
        >>> tiny = TurntableSettings(categories=("coffee_mug",), instances_per_category=1, views_per_video=2)
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     root = ensure_turntable(tmp, tiny, workers=1, progress=False)
        ...     ds = RGBDObjectDataset(root, categories=["coffee_mug"], videos=(1, 4))
        ...     s = ds[0]
        >>> len(ds), s["rgb"].shape[0], s["category"], 0 <= s["pose"] < 360
        (4, 3, 'coffee_mug', True)
    """

    def __init__(self, root: str | os.PathLike, categories: Sequence[str] | None = None,
                 videos: Iterable[int] = (1, 4), frame_step: int = 1, skip_bad: bool = False,
                 require_pose: bool = True) -> None:
        if isinstance(frame_step, bool) or not isinstance(frame_step, int) or frame_step < 1:
            raise ValueError(f"frame_step must be an integer >= 1, got {frame_step!r}")
        if isinstance(categories, str):
            raise TypeError(f"categories must be a list of names, got the string {categories!r}")
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"{self.root}: dataset root is not a directory")
        try:
            self.videos = tuple(sorted({int(v) for v in videos}))
        except (TypeError, ValueError):
            raise TypeError(f"videos must be an iterable of ints, got {videos!r}") from None
        self.frame_step = frame_step
        self.skip_bad = bool(skip_bad)
        self.require_pose = bool(require_pose)
        self.n_skipped_bad = 0
        self.n_skipped_no_pose = 0
        self._warned_mask = False

        available = sorted(d.name for d in self.root.iterdir() if d.is_dir() and not d.name.startswith("."))
        if categories is None:
            cats = available
        else:
            cats = sorted(set(categories))
            missing = [c for c in cats if c not in available]
            if missing:
                raise DatasetError(f"{self.root}: no category folder for {missing}; available: {available}")
        self.records: list[FrameRecord] = self._scan(cats)
        if not self.records:
            raise DatasetError(
                f"{self.root}: no matching frames (categories={cats or 'none found'}, videos={self.videos}, "
                f"require_pose={self.require_pose}); expected files like "
                f"<category>/<category>_<k>/<category>_<k>_<video>_<frame>_crop.png")
        self.categories: list[str] = sorted({r.category for r in self.records})
        self._report()

    # -- index scan --------------------------------------------------------------
    def _bad(self, err: DatasetError) -> None:
        if not self.skip_bad:
            raise err
        self.n_skipped_bad += 1
        warnings.warn(f"skipping bad frame: {err}", DatasetWarning, stacklevel=3)

    def _scan(self, cats: list[str]) -> list[FrameRecord]:
        out: list[FrameRecord] = []
        no_mask: list[str] = []
        for cat in cats:
            cdir = self.root / cat
            for idir in sorted(d for d in cdir.iterdir() if d.is_dir()):
                m = re.fullmatch(re.escape(cat) + r"_(\d+)", idir.name)
                if m is None:
                    self._bad(DatasetError(f"{idir}: instance folder must be named {cat}_<number>"))
                    continue
                stems: dict[str, set[str]] = {}
                for f in sorted(os.listdir(idir)):
                    kind = next((k for k in KINDS if f.endswith("_" + k)), None)
                    if kind is None:
                        continue  # unrelated file
                    stem = f[: -len(kind) - 1]
                    stems.setdefault(stem, set()).add(kind)
                per_video: dict[int, list[tuple[int, str, set[str]]]] = {}
                for stem, kinds in stems.items():
                    sm = STEM.match(stem)
                    if sm is None or f"{sm['category']}_{sm['instance']}" != idir.name:
                        self._bad(DatasetError(
                            f"{idir / (stem + '_' + sorted(kinds)[0])}: malformed file name; expected "
                            f"{idir.name}_<video>_<frame>_<kind> with integer video and frame"))
                        continue
                    video, frame = int(sm["video"]), int(sm["frame"])
                    if video in self.videos:
                        per_video.setdefault(video, []).append((frame, stem, kinds))
                for video in sorted(per_video):
                    frames = sorted(per_video[video])
                    annotated = []
                    for frame, stem, kinds in frames:
                        if "pose.txt" not in kinds and self.require_pose:
                            self.n_skipped_no_pose += 1
                            continue
                        annotated.append((frame, stem, kinds))
                    for j, (frame, stem, kinds) in enumerate(annotated):
                        if j % self.frame_step:
                            continue
                        base = str(idir / stem)
                        try:
                            for k in ("crop.png", "depthcrop.png", "loc.txt"):
                                if k not in kinds:
                                    raise DatasetError(f"{base}_{k}: file is missing")
                            pose = read_pose(f"{base}_pose.txt") if "pose.txt" in kinds else float("nan")
                            loc = read_loc(f"{base}_loc.txt")
                        except DatasetError as e:
                            self._bad(e)
                            continue
                        has_mask = "maskcrop.png" in kinds
                        if not has_mask:
                            no_mask.append(f"{base}_maskcrop.png")
                        out.append(FrameRecord(cat, idir.name, video, frame, pose, loc, base, has_mask))
        if no_mask:
            self._warned_mask = True
            warnings.warn(f"{len(no_mask)} frame(s) have no maskcrop.png (e.g. {no_mask[0]}); using depth > 0 "
                          f"as their mask", DatasetWarning, stacklevel=3)
        return out

    def _report(self) -> None:
        logger.info("%s: %d frames in %d categories; skipped %d frames without pose.txt and %d bad frames",
                    self.root, len(self.records), len(self.categories), self.n_skipped_no_pose, self.n_skipped_bad)
        if self.n_skipped_bad:
            warnings.warn(f"{self.root}: skipped {self.n_skipped_bad} bad frame(s) in total", DatasetWarning,
                          stacklevel=3)

    def validate(self, progress: bool = True) -> int:
        """Decode every frame once and drop those that fail (requires ``skip_bad=True``).

        Each dropped frame gets one warning and is counted in ``n_skipped_bad``.

        Returns:
            The number of frames dropped by this call.
        """
        if not self.skip_bad:
            raise ValueError("validate() drops bad frames, so it needs skip_bad=True; with skip_bad=False a bad "
                             "frame raises DatasetError when it is loaded")
        it = self.records
        if progress:
            from tqdm import tqdm

            it = tqdm(it, desc="validating frames", unit="frame")
        keep, dropped = [], 0
        for rec in it:
            try:
                load_frame(rec)
                keep.append(rec)
            except DatasetError as e:
                dropped += 1
                self._bad(e)
        self.records = keep
        if dropped:
            warnings.warn(f"{self.root}: validate() dropped {dropped} bad frame(s); {self.n_skipped_bad} skipped in "
                          f"total", DatasetWarning, stacklevel=2)
        if not self.records:
            raise DatasetError(f"{self.root}: every frame failed validation")
        self.categories = sorted({r.category for r in self.records})
        return dropped

    # -- access ------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, i: int) -> dict:
        if not isinstance(i, (int, np.integer)) or isinstance(i, bool):
            raise TypeError(f"index must be an int, got {type(i).__name__}")
        n = len(self.records)
        if not -n <= i < n:
            raise IndexError(f"index {i} out of range for a dataset of {n} frames")
        rec = self.records[int(i)]
        arr = load_frame(rec)
        rgb = torch.from_numpy(np.ascontiguousarray(arr["rgb"].transpose(2, 0, 1))).float().div_(255.0)
        depth = torch.from_numpy(arr["depth"].astype(np.float32) / 1000.0)[None]
        mask = torch.from_numpy(arr["mask"])[None]
        return {
            "rgb": rgb,
            "depth": depth,
            "mask": mask,
            "pose": float(rec.pose),
            "category": rec.category,
            "instance": rec.instance,
            "video": rec.video,
            "frame": rec.frame,
            "loc": rec.loc,
            "path": rec.path,
        }

    def __repr__(self) -> str:
        return (f"RGBDObjectDataset(root={str(self.root)!r}, frames={len(self)}, categories={len(self.categories)}, "
                f"videos={self.videos}, frame_step={self.frame_step}, skipped_no_pose={self.n_skipped_no_pose}, "
                f"skipped_bad={self.n_skipped_bad})")
