"""The protocol's inputs: the data root, the train/test datasets, their groups and the
cached descriptors of each group."""

from __future__ import annotations

import logging
from collections import defaultdict
from pathlib import Path

import torch

from rgbdpose.cache import StageCache
from rgbdpose.config import Config, ConfigError
from rgbdpose.data import RGBDObjectDataset, collate, ensure_turntable
from rgbdpose.errors import ExperimentError
from rgbdpose.features.descriptors import FeatureSet, compute_features
from rgbdpose.features.settings import FeatureSettings

from .environment import Timer

__all__ = [
    "resolve_data_root",
    "open_dataset",
    "open_datasets",
    "group_key",
    "split_groups",
    "eval_groups",
    "feature_description",
    "load_features",
    "check_finite",
    "cnn_inputs",
]

log = logging.getLogger("rgbdpose")


def resolve_data_root(cfg: Config, timer: Timer, progress: bool) -> Path:
    """The dataset root: ``data.root`` if given, else the embedded set (rendered once)."""
    if cfg.data.root is not None:
        root = Path(cfg.data.root).expanduser()
        if not root.is_dir():
            raise ConfigError(f"data.root={cfg.data.root} is not a folder")
        return root
    render = cfg.data.turntable.render_settings()
    with timer("render"):
        return Path(ensure_turntable(Path(cfg.data.cache_dir), render, progress=progress))


def open_dataset(cfg: Config, root: Path, videos) -> RGBDObjectDataset:
    """The frames of ``videos`` under ``root``, with the config's categories and frame step."""
    d = cfg.data
    cats = list(d.categories) if d.categories is not None else None
    return RGBDObjectDataset(root, categories=cats, videos=tuple(videos), frame_step=d.frame_step, skip_bad=d.skip_bad)


def open_datasets(cfg: Config, root: Path) -> tuple[RGBDObjectDataset, RGBDObjectDataset]:
    """The training and test datasets of the protocol; bad frames dropped up front with skip_bad."""
    d = cfg.data
    train_ds = open_dataset(cfg, root, d.train_videos)
    test_ds = open_dataset(cfg, root, d.test_videos)
    if d.skip_bad:
        train_ds.validate(progress=cfg.progress)
        test_ds.validate(progress=cfg.progress)
    if len(train_ds) == 0:
        raise ExperimentError(f"no training images (videos {list(d.train_videos)}) under {root}")
    if len(test_ds) == 0:
        raise ExperimentError(f"no test images (videos {list(d.test_videos)}) under {root}")
    return train_ds, test_ds


def group_key(record, level: str) -> str:
    """The group a frame's model belongs to: its category, or its instance."""
    return record.category if level == "category" else record.instance


def _indices_by_group(ds: RGBDObjectDataset, level: str) -> dict[str, list[int]]:
    out = defaultdict(list)
    for i, r in enumerate(ds.records):
        out[group_key(r, level)].append(i)
    return out


def split_groups(train_ds: RGBDObjectDataset, test_ds: RGBDObjectDataset, level: str) -> dict[str, tuple[list, list]]:
    """Group -> (train indices, test indices), for groups present in both splits."""
    tr, te = _indices_by_group(train_ds, level), _indices_by_group(test_ds, level)
    groups = {}
    for g in sorted(set(tr) | set(te)):
        if g not in tr:
            log.warning("%s %s has test images but no training images: skipped", level, g)
            continue
        if g not in te:
            log.warning("%s %s has no test images: skipped", level, g)
            continue
        groups[g] = (tr[g], te[g])
    return groups


def eval_groups(test_ds: RGBDObjectDataset, level: str) -> dict[str, list[int]]:
    """Group -> test indices (what eval scores; the training split is not needed)."""
    return dict(_indices_by_group(test_ds, level))


def feature_key_settings(settings: FeatureSettings) -> dict:
    """The descriptor settings that key the feature cache. With the default Geometric Blur the
    later ``local`` and ``sift_patch`` settings are left out (``sift_patch`` does not change GB
    features), so that caches made before they existed stay valid."""
    d = settings.to_dict()
    if d["local"] == "gb":
        del d["local"], d["sift_patch"]
    # keyed by the names the caches were made with (renamed 2026-12-22), so they stay valid
    return {{"gb_blur_slope": "gb_alpha", "gb_blur_base": "gb_beta"}.get(k, k): v for k, v in d.items()}


def feature_description(ds: RGBDObjectDataset, idx: list[int], cfg: Config) -> dict:
    """Everything a feature set depends on: the images and the descriptor settings."""
    return {
        "root": str(Path(ds.root).resolve()),
        "images": [ds.records[i].path for i in idx],
        "settings": feature_key_settings(cfg.features),
        "crop_size": cfg.data.crop_size,
    }


def load_features(
    ds: RGBDObjectDataset,
    idx: list[int],
    name: str,
    cfg: Config,
    cache: StageCache,
    device: torch.device,
) -> tuple[FeatureSet, bool]:
    """Descriptors of ``ds[idx]``, from the cache when the same images and settings made them."""
    settings = cfg.features

    def compute():
        feats = []
        bs = settings.batch_size
        for i in range(0, len(idx), bs):
            samples = [ds[j] for j in idx[i : i + bs]]
            batch = collate(samples, size=(cfg.data.crop_size, cfg.data.crop_size))
            for k in ("rgb", "depth", "mask"):
                batch[k] = batch[k].to(device)
            feats.append(compute_features(batch, settings).to("cpu"))
        return FeatureSet.cat(feats).to_state()

    state, reused = cache.get_or_compute(name, feature_description(ds, idx, cfg), compute)
    return FeatureSet.from_state(state).to(device), reused


def check_finite(t: torch.Tensor, stage: str, group: str, paths: list[str] | None = None) -> None:
    """Stop with the stage, the group and the first bad image when ``t`` holds NaN or inf."""
    if t.is_floating_point() and not torch.isfinite(t).all():
        bad = (~torch.isfinite(t)).reshape(t.shape[0], -1).any(1).nonzero().flatten().tolist()
        where = ""
        if paths is not None and bad:
            where = f"; first bad image: {paths[bad[0]]}"
        raise ExperimentError(f"non-finite values after the {stage} stage in {group} ({len(bad)} rows){where}")


def cnn_inputs(ds: RGBDObjectDataset, idx: list[int], cfg: Config) -> torch.Tensor:
    """The CNN baseline's input planes (RGB, depth, holes, mask) of ``ds[idx]``."""
    from rgbdpose.baselines import prepare_rgbd

    out = []
    for i in range(0, len(idx), 128):
        b = collate([ds[j] for j in idx[i : i + 128]], size=(cfg.data.crop_size, cfg.data.crop_size))
        out.append(prepare_rgbd(b["rgb"], b["depth"], b["mask"], size=cfg.cnn.input_size))
    return torch.cat(out)
