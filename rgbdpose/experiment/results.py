"""The per-group result: what the metrics, the CSV, the figures and resume read of one group.

A :class:`GroupResult` holds plain arrays and lists (no descriptors, no models) and round-trips
through :meth:`GroupResult.to_state` / :meth:`GroupResult.from_state` with
``torch.load(weights_only=True)``, which is how a finished group is saved for resume.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from rgbdpose.features.descriptors import FeatureSet

__all__ = ["Labels", "Sweep", "GroupResult"]


@dataclass
class Labels:
    """What the reports need of a test split: labels only, no descriptors.

    Attributes:
        poses: (m,) float64 true yaw in degrees.
        videos: (m,) int64 video ids.
        categories, instances, paths: per-image strings.
    """

    poses: torch.Tensor
    videos: torch.Tensor
    categories: list
    instances: list
    paths: list

    @classmethod
    def of(cls, fs: FeatureSet) -> "Labels":
        return cls(fs.poses.cpu(), fs.videos.cpu(), list(fs.categories), list(fs.instances), list(fs.paths))

    def __len__(self) -> int:
        return len(self.paths)

    def to_state(self) -> dict:
        return {"poses": self.poses, "videos": self.videos, "categories": self.categories,
                "instances": self.instances, "paths": self.paths}


@dataclass
class Sweep:
    """Test predictions of a ridge on ``η_rgb K + (1 − η_rgb) G`` along a grid of η_rgb.

    Attributes:
        eta: (P,) the grid.
        pred: (P, m) predicted yaw in degrees, one row per grid point.
        alpha: (P,) the ridge λ of each grid point (chosen on the training videos), or None.
        heldout: (P,) the held-out training error (degrees) of each grid point, or None.
    """

    eta: np.ndarray
    pred: np.ndarray
    alpha: np.ndarray | None = None
    heldout: np.ndarray | None = None

    def to_state(self) -> dict:
        out = {"eta": torch.as_tensor(self.eta), "pred": torch.as_tensor(self.pred)}
        for k in ("alpha", "heldout"):
            if getattr(self, k) is not None:
                out[k] = torch.as_tensor(getattr(self, k))
        return out

    @classmethod
    def from_state(cls, state: dict) -> "Sweep":
        alpha, held = state.get("alpha"), state.get("heldout")
        return cls(eta=state["eta"].numpy(), pred=state["pred"].numpy(), alpha=None if alpha is None else alpha.numpy(),
                   heldout=None if held is None else held.numpy())


@dataclass
class GroupResult:
    """One group's (category's or instance's) test result.

    Attributes:
        group: the group's name.
        test: the test images' labels.
        predictions: metrics key -> (m,) predicted yaw in degrees.
        weights: metrics key -> ``{"rgb": η_rgb, "depth": η_depth}`` of methods with weights.
        histories: metrics key -> the optimiser history (learned MKL, the CNN).
        sweep: the kernel-weight sweep, or None when it was not asked for.
        train_n: the number of training images.
        train_paths: their paths.
        projector: (n_train, d) per-image mean of the embedded local features, or None.
        hyperparameters: metrics key -> the λ, scales and η the method's fit used.
        kernel_stats: off-diagonal mean/std/min/max of K, G and their test rows, or None.

    Example:
        >>> t = Labels(torch.tensor([10.0]), torch.tensor([2]), ["cup"], ["cup_1"], ["cup_1_2_1"])
        >>> r = GroupResult("cup", t, predictions={"MKR": np.array([12.0])})
        >>> GroupResult.from_state(r.to_state()).predictions["MKR"].tolist()
        [12.0]
    """

    group: str
    test: Labels
    predictions: dict = field(default_factory=dict)
    weights: dict = field(default_factory=dict)
    histories: dict = field(default_factory=dict)
    sweep: Sweep | None = None
    train_n: int = 0
    train_paths: list = field(default_factory=list)
    projector: torch.Tensor | None = None
    hyperparameters: dict = field(default_factory=dict)
    kernel_stats: dict | None = None

    def to_state(self) -> dict:
        """Plain types and tensors (loadable with ``weights_only=True``)."""
        out = {
            "group": self.group,
            "predictions": {k: torch.as_tensor(v) for k, v in self.predictions.items()},
            "weights": self.weights,
            "histories": self.histories,
            "sweep": None if self.sweep is None else self.sweep.to_state(),
            "test": self.test.to_state(),
            "train_n": self.train_n,
            "train_paths": self.train_paths,
            "hyperparameters": self.hyperparameters,
            "kernel_stats": self.kernel_stats,
        }
        if self.projector is not None:
            out["projector"] = self.projector
        return out

    @classmethod
    def from_state(cls, state: dict) -> "GroupResult":
        return cls(
            group=state["group"],
            test=Labels(**state["test"]),
            predictions={k: v.numpy() for k, v in state["predictions"].items()},
            weights=state["weights"],
            histories=state["histories"],
            sweep=None if state["sweep"] is None else Sweep.from_state(state["sweep"]),
            train_n=state.get("train_n", 0),
            train_paths=state.get("train_paths", []),
            projector=state.get("projector"),
            hyperparameters=state.get("hyperparameters", {}),
            kernel_stats=state.get("kernel_stats"),
        )
