"""The kernel stage: the visual kernel K and the depth kernel G of one category, at a grid of bandwidths.

K is the mean-map set kernel on the embedded local features, G the RBF kernel on the embedded
dHOG (docs/method.md §3). Bandwidths are the median heuristic of the training coordinates times
a scale. The stage computes both kernels at every scale of a grid in one pass over the feature
pairs (the pairs dominate the cost; the extra exponentials are cheap), so that the regression
stage can choose bandwidths on held-out training data without recomputing distances. Between
two grid nodes the visual kernel is interpolated linearly in log-scale (a convex combination of
two PSD kernels, so still PSD), which makes it differentiable in a learned scale; the depth
kernel is exact at any scale.

Settings the paper leaves open, each a :class:`KernelSettings` field:

* ``normalize``: ``"cosine"`` (K_ab / sqrt(K_aa K_bb), unit diagonal; default), ``"none"``,
  ``"trace"`` (divide by the mean training diagonal) or ``"center"`` (cosine, then centring in
  feature space, Schölkopf, Smola & Müller 1998, eq. for the centred test kernel).
* ``train_rows``: ``"in-sample"`` (the training coordinates are the eigenmap's own, the paper's
  reading) or ``"out-of-sample"`` (every training image is embedded like a test image, with
  itself left out, so training and test rows of the kernels are built the same way).
* ``depth_features``: G on the dHOG ``"embedding"`` (the paper) or on the ``"raw"`` descriptor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Tuple

import torch
from torch import Tensor

from rgbdpose.kernels import median_heuristic, normalize_kernel, set_kernel, set_kernel_diag
from rgbdpose.kernels.random_features import orthogonal_frequencies, rff_mean_map
from rgbdpose.settings import positive, positive_int, positive_list, setting, to_dict, validate

__all__ = ["KernelSettings", "ImageKernels"]


def _scales(v) -> str | None:
    """The scale grid may be empty (fixed scales only), else positive numbers."""
    return None if len(v) == 0 else positive_list(v)


@dataclass(frozen=True)
class KernelSettings:
    """Settings of the kernel stage (see the module docstring); ``kernels:`` in the run config."""

    #: cosine: K_ij / sqrt(K_ii K_jj) before combining; none: raw values; trace: K / mean diag;
    #: center: cosine, then centring in feature space (both kernels).
    normalize: Literal["cosine", "none", "trace", "center"] = "cosine"
    #: Bandwidths are the median heuristic times these factors (the fixed values; with
    #: regression.select=grid each method chooses among scale_grid on held-out training data).
    rgb_bandwidth_scale: float = setting(1.0, check=positive)
    depth_bandwidth_scale: float = setting(1.0, check=positive)
    #: Scales at which both kernels are computed for selection (the fixed scales are added).
    scale_grid: Tuple[float, ...] = setting((0.25, 0.5, 1.0, 2.0, 4.0), check=_scales)
    #: in-sample: training rows from the eigenmap itself; out-of-sample: every training image
    #: embedded like a test image, itself left out (an ablation, docs/fusion.md).
    train_rows: Literal["in-sample", "out-of-sample"] = "in-sample"
    #: G on the dHOG embedding (the paper) or on the raw dHOG descriptor.
    depth_features: Literal["embedding", "raw"] = "embedding"
    #: The visual kernel: exact (mean-map set kernel, O(n^2 K^2 d)) or rff (inner products
    #: of random Fourier mean maps, O(n K d D + n^2 D); see docs/embedding.md).
    set_kernel: Literal["exact", "rff"] = "exact"
    #: Orthogonal random frequencies of the rff kernel (2x as many features).
    rff_frequencies: int = setting(1024, check=positive_int)
    #: Seeds the random frequencies; the run's top-level ``seed``.
    seed: int = setting(0, config=False)

    def __post_init__(self):
        object.__setattr__(self, "scale_grid", tuple(float(s) for s in self.scale_grid))
        validate(self, "kernels")

    def nodes(self, which: str) -> tuple[float, ...]:
        """Sorted scales at which the ``"rgb"`` or ``"depth"`` kernel is computed."""
        fixed = self.rgb_bandwidth_scale if which == "rgb" else self.depth_bandwidth_scale
        if which == "rgb" and self.set_kernel == "rff":
            return (float(fixed),)  # rff frequencies are drawn for one bandwidth
        return tuple(sorted(set(self.scale_grid) | {float(fixed)}))

    def to_dict(self) -> dict:
        return to_dict(self)


def _off_diagonal_stats(k: Tensor, square: bool) -> dict:
    vals = k[~torch.eye(k.shape[0], dtype=torch.bool, device=k.device)] if square else k.reshape(-1)
    return {"mean": float(vals.mean()), "std": float(vals.std()), "min": float(vals.min()), "max": float(vals.max())}


class ImageKernels:
    """K and G of one category: training kernels at a grid of scales, test kernels on demand.

    Args:
        embedding: a fitted :class:`rgbdpose.pipeline.CategoryEmbedding`.
        train: the category's training :class:`rgbdpose.pipeline.FeatureSet`.
        settings: :class:`KernelSettings`.

    Every method of a category shares one instance (the set kernel costs O(n² K² d)).
    ``test(features, rgb_scale, depth_scale)`` memoises the test-vs-train kernels of the last
    feature set it saw, at every grid scale.
    """

    def __init__(self, embedding, train, settings: KernelSettings = KernelSettings(), *, _state: dict | None = None):
        self.embedding = embedding
        self.settings = settings
        self.train_valid = train.valid if train is not None else _state["train_valid"]
        self.rgb_nodes = torch.tensor(settings.nodes("rgb"), dtype=torch.float64)
        self.depth_nodes = torch.tensor(settings.nodes("depth"), dtype=torch.float64)
        self._memo = None
        if _state is not None:
            self._load(_state)
            return
        Y, Z = self._train_coordinates(train)
        self.sigma_rgb = float(median_heuristic(Y, self.train_valid))
        self.sigma_depth = float(median_heuristic(Z))
        if settings.set_kernel == "rff":
            self._rff_frequencies(Y)
            mu = rff_mean_map(Y, self.train_valid, self.frequencies)
            self.mean_map = mu
            raw = (mu @ mu.T)[None]
        else:
            raw = set_kernel(Y, self.train_valid, Y, self.train_valid, self.sigma_rgb * self.rgb_nodes.to(Y.dtype))
        self.raw_K = raw.double()  # (S, n, n)
        self.diag_K = torch.diagonal(self.raw_K, dim1=-2, dim2=-1).clone()  # (S, n)
        self.sq_dist_Z = torch.cdist(Z.double(), Z.double()).square()
        self._Y, self._Z = Y, Z

    # ------------------------------------------------------------------ coordinates
    def _train_coordinates(self, train) -> tuple[Tensor, Tensor]:
        s = self.settings
        if s.train_rows == "in-sample":
            Y, Z = self.embedding.train_embeddings()
        else:
            Y, Z = self.embedding.transform_leave_one_out(train)
        if s.depth_features == "raw":
            Z = train.dhog
        return Y, Z

    def _test_coordinates(self, features) -> tuple[Tensor, Tensor]:
        Yt, Zt = self.embedding.transform(features)
        if self.settings.depth_features == "raw":
            Zt = features.dhog
        return Yt, Zt

    def _rff_frequencies(self, Y: Tensor) -> None:
        s = self.settings
        self.frequencies = orthogonal_frequencies(Y.shape[-1], int(s.rff_frequencies), self.sigma_rgb * s.rgb_bandwidth_scale,
                                                  seed=int(s.seed), dtype=Y.dtype, device=Y.device)

    # ------------------------------------------------------------------ bandwidth interpolation
    @staticmethod
    def _interp(nodes: Tensor, stack: Tensor, scale) -> Tensor:
        """``stack`` (S, ...) at ``scale``: exact on a node, linear in log-scale between nodes."""
        if nodes.numel() == 1:
            if not isinstance(scale, Tensor) and not math.isclose(float(scale), float(nodes[0]), rel_tol=1e-9):
                raise ValueError(f"the rgb kernel exists only at scale {float(nodes[0])}, got {float(scale)}")
            return stack[0]
        x = torch.log(scale if isinstance(scale, Tensor) else torch.tensor(float(scale), dtype=torch.float64))
        x = x.to(torch.float64)
        ln = torch.log(nodes).to(x.device)
        lo_bound, hi_bound = float(ln[0]), float(ln[-1])
        if float(x.detach()) < lo_bound - 1e-9 or float(x.detach()) > hi_bound + 1e-9:
            raise ValueError(
                f"rgb bandwidth scale {float(torch.exp(x.detach())):.4g} is outside the computed grid "
                f"[{float(nodes[0]):.4g}, {float(nodes[-1]):.4g}]"
            )
        x = x.clamp(lo_bound, hi_bound)
        i = int(torch.searchsorted(ln, x.detach().reshape(1), right=True).clamp(1, ln.numel() - 1))
        t = (x - ln[i - 1]) / (ln[i] - ln[i - 1])
        return (1 - t) * stack[i - 1] + t * stack[i]

    def _gamma_depth(self, depth_scale) -> Tensor:
        s = depth_scale if isinstance(depth_scale, Tensor) else torch.tensor(float(depth_scale), dtype=torch.float64)
        s = s.to(torch.float64) * self.sigma_depth
        return 1.0 / (2.0 * s * s)

    # ------------------------------------------------------------------ normalisation
    def _normalise(self, K: Tensor, d_rows: Tensor, d_cols: Tensor, K_train: Tensor | None, which: str) -> Tensor:
        """Normalise a train (``K_train`` None) or test kernel; ``which`` is ``"rgb"`` or ``"depth"``."""
        mode = self.settings.normalize
        if mode == "none":
            return K
        if mode == "trace":
            return K / d_cols.mean() if which == "rgb" else K
        K = normalize_kernel(K, d_rows, d_cols) if which == "rgb" else K
        if mode == "cosine":
            return K
        # centre in feature space: φ ↦ φ − mean of the training φ
        ref = K if K_train is None else K_train
        col = ref.mean(0)
        total = ref.mean()
        row = K.mean(1, keepdim=True)
        return K - col[None, :] - row + total

    def train(self, rgb_scale=None, depth_scale=None) -> tuple[Tensor, Tensor]:
        """Normalised training kernels ``(n, n)`` at the scales (default: the fixed ones)."""
        s = self.settings
        rgb_scale = s.rgb_bandwidth_scale if rgb_scale is None else rgb_scale
        depth_scale = s.depth_bandwidth_scale if depth_scale is None else depth_scale
        if self.raw_K is None:
            raise ValueError("these ImageKernels were rebuilt for prediction only: no training kernels")
        diag = self._interp(self.rgb_nodes, self.diag_K, rgb_scale)
        K = self._normalise(self._interp(self.rgb_nodes, self.raw_K, rgb_scale), diag, diag, None, "rgb")
        G = self._normalise(torch.exp(-self.sq_dist_Z * self._gamma_depth(depth_scale)), None, None, None, "depth")
        return K, G

    @property
    def K(self) -> Tensor:
        return self.train()[0]

    @property
    def G(self) -> Tensor:
        return self.train()[1]

    # ------------------------------------------------------------------ test kernels
    def _test_stack(self, features):
        if self._memo is not None and self._memo[0] is features:
            return self._memo[1]
        Y, Z = self._Y, self._Z
        Yt, Zt = self._test_coordinates(features)
        if self.settings.set_kernel == "rff":
            mu_t = rff_mean_map(Yt, features.valid, self.frequencies.to(Yt.device))
            raw = (mu_t @ self.mean_map.to(Yt.device).T)[None]
            dt = mu_t.square().sum(1)[None]
        else:
            sig = self.sigma_rgb * self.rgb_nodes.to(Yt.dtype)
            raw = set_kernel(Yt, features.valid, Y, self.train_valid, sig)
            dt = set_kernel_diag(Yt, features.valid, sig)
        out = (raw.double(), dt.double(), torch.cdist(Zt.double(), Z.double().to(Zt.device)).square())
        self._memo = (features, out)  # holding `features` keeps its id from being reused
        return out

    def test(self, features, rgb_scale=None, depth_scale=None) -> tuple[Tensor, Tensor]:
        """Normalised test-vs-train kernels ``(m, n)`` at the scales (default: the fixed ones)."""
        s = self.settings
        rgb_scale = s.rgb_bandwidth_scale if rgb_scale is None else rgb_scale
        depth_scale = s.depth_bandwidth_scale if depth_scale is None else depth_scale
        raw, dt, d2 = self._test_stack(features)
        rawKt = self._interp(self.rgb_nodes, raw, rgb_scale)
        dt_ = self._interp(self.rgb_nodes, dt, rgb_scale)
        diag = self._interp(self.rgb_nodes, self.diag_K, rgb_scale).to(rawKt.device)
        K_train = G_train = None
        if self.settings.normalize == "center":
            K_train, G_train = self.train(rgb_scale, depth_scale)
        Kt = self._normalise(rawKt, dt_, diag, K_train, "rgb")
        Gt = torch.exp(-d2 * self._gamma_depth(depth_scale).to(d2.device))
        Gt = self._normalise(Gt, None, None, G_train, "depth")
        return Kt, Gt

    # ------------------------------------------------------------------ diagnostics and state
    def stats(self, features=None) -> dict:
        """Off-diagonal mean, spread and range of K and G (and of the test kernels) at the fixed scales."""
        K, G = self.train()
        out = {"K": _off_diagonal_stats(K, True), "G": _off_diagonal_stats(G, True)}
        if features is not None:
            Kt, Gt = self.test(features)
            out["K_test"] = _off_diagonal_stats(Kt, False)
            out["G_test"] = _off_diagonal_stats(Gt, False)
        return out

    def to_state(self) -> dict:
        """What prediction needs (no training kernel): coordinates, bandwidths, diagonals; plain types."""
        state = {
            "settings": self.settings.to_dict(),
            "sigma_rgb": self.sigma_rgb,
            "sigma_depth": self.sigma_depth,
            "train_valid": self.train_valid.cpu(),
            "diag_K": self.diag_K.cpu(),
        }
        # the coordinates only when the embedding cannot give them back (it is saved beside this)
        if self.settings.train_rows != "in-sample":
            state["Y"] = self._Y.cpu()
        if self.settings.train_rows != "in-sample" or self.settings.depth_features != "embedding":
            state["Z"] = self._Z.cpu()
        if self.settings.normalize == "center" and self.raw_K is not None:
            state["raw_K"] = self.raw_K.cpu()
            state["sq_dist_Z"] = self.sq_dist_Z.cpu()
        return state

    def _load(self, state: dict) -> None:
        self.sigma_rgb = float(state["sigma_rgb"])
        self.sigma_depth = float(state["sigma_depth"])
        Y, Z = self.embedding.train_embeddings()
        self._Y, self._Z = state.get("Y", Y), state.get("Z", Z)
        self.diag_K = state["diag_K"]
        self.raw_K = state.get("raw_K")
        self.sq_dist_Z = state.get("sq_dist_Z")
        if self.settings.set_kernel == "rff":
            self._rff_frequencies(self._Y)
            self.mean_map = rff_mean_map(self._Y, self.train_valid, self.frequencies)

    @classmethod
    def from_state(cls, state: dict, embedding) -> "ImageKernels":
        settings = dict(state["settings"])
        settings["scale_grid"] = tuple(settings["scale_grid"])
        return cls(embedding, None, KernelSettings(**settings), _state=state)
