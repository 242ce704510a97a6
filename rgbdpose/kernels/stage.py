"""The kernel stage: the visual kernel K and the depth kernel G of one category, at a grid of bandwidths.

K is the mean-map set kernel on the embedded local features, G the RBF kernel on the embedded
dHOG (docs/method.md §3). Bandwidths are the median heuristic of the training coordinates times
a scale. The stage computes the visual kernel at every scale of a grid in one pass over the
feature pairs (the pairs dominate the cost; the extra exponentials are cheap), so that the
regression stage can choose bandwidths on held-out training data without recomputing distances;
any other scale costs one more pass, exact and differentiable in the scale (a learned value).
The depth kernel is a closed form at any scale. Its store and checkpoint are
:class:`rgbdpose.kernels.stage_store.StageStore`'s.

Settings the paper leaves open, each a :class:`KernelSettings` field:

* ``normalize``: ``"none"`` (the default), ``"cosine"`` (K_ab / sqrt(K_aa K_bb), unit diagonal),
  ``"trace"`` (divide by the mean training diagonal) or ``"center"`` (cosine, then centring in
  feature space, Schölkopf, Smola & Müller 1998, eq. for the centred test kernel).
* ``train_rows``: ``"in-sample"`` (the training coordinates are the eigenmap's own, the paper's
  reading) or ``"out-of-sample"`` (every training image is embedded like a test image, with
  itself left out, so training and test rows of the kernels are built the same way), or
  ``"depth-out-of-sample"`` (the visual rows in sample, the depth rows so: G's training rows built
  by the same out-of-sample map as its test rows, e.g. the 20-neighbour one).
* ``depth_features``: G on the dHOG ``"embedding"`` (the paper) or on the ``"raw"`` descriptor.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from rgbdpose.kernels import (exact_set_kernel, exact_set_kernel_diag, kernel_at_bandwidth, median_heuristic,
                              normalize_kernel, set_kernel, set_kernel_diag, set_kernel_with_slope,
                              set_kernels_with_slopes)
from rgbdpose.kernels.random_features import orthogonal_frequencies, rff_mean_map
from rgbdpose.kernels.settings import KernelSettings
from rgbdpose.kernels.stage_store import STORE_VERSION, StageStore

__all__ = ["ImageKernels", "STORE_VERSION"]


def _off_diagonal_stats(k: Tensor, square: bool) -> dict:
    vals = k[~torch.eye(k.shape[0], dtype=torch.bool, device=k.device)] if square else k.reshape(-1)
    return {"mean": float(vals.mean()), "std": float(vals.std()), "min": float(vals.min()), "max": float(vals.max())}


class ImageKernels(StageStore):
    """K and G of one category: training kernels at any bandwidth scale, test kernels on demand.

    Args:
        embedding: a fitted :class:`rgbdpose.embedding.category.CategoryEmbedding`.
        train: the category's training :class:`rgbdpose.features.descriptors.FeatureSet`.
        settings: :class:`KernelSettings`.

    Every method of a category shares one instance (the set kernel costs O(n² K² d)). The
    visual kernel is exact at every scale: the grid's scales are computed in one pass at
    construction, any other scale (a bracketing search's extension, a learned value) in one
    more pass when first asked for, and kept. ``test(features, rgb_scale, depth_scale)``
    memoises the test-vs-train kernels of the last feature set it saw, at every scale asked.
    """

    def __init__(self, embedding, train, settings: KernelSettings = KernelSettings(), *, store: dict | None = None,
                 slopes: bool = False, _state: dict | None = None):
        self.embedding = embedding
        self.settings = settings
        # with `slopes`, every pass also keeps the bandwidth slope S of each scale it makes (one
        # more product and sum per feature pair and scale): a later differentiable request at one of those scales
        # (learned MKL's visual-scale search starts at the fixed scale) then makes no pass
        self.keep_slopes = bool(slopes) and settings.set_kernel == "exact"
        self.train_valid = train.valid if train is not None else _state["train_valid"]
        self._rgb: dict[float, tuple[Tensor | None, Tensor]] = {}  # scale -> (raw K (n, n) or None, diag (n,))
        # scale -> (raw K, S) in the coordinates' dtype: K with its bandwidth slope, from which a
        # differentiable K is rebuilt without another pass (kernel_at_bandwidth)
        self._slope: dict[float, tuple[Tensor, Tensor]] = {}
        self._memo = None
        self._stored_test = None  # the test rows of a loaded store, used when their images come
        self.passes = 0  # passes over the feature pairs this instance has made (a store saves them)
        if _state is not None:
            self._load(_state)
            return
        Y, Z = self._train_coordinates(train)
        self._Y, self._Z = Y, Z
        self.sigma_rgb = float(median_heuristic(Y, self.train_valid))
        self.sigma_depth = float(median_heuristic(Z))
        if store is not None:
            self._restore(store)
        if settings.set_kernel == "rff":
            self._rff_frequencies(Y)
            mu = rff_mean_map(Y, self.train_valid, self.frequencies)
            self.mean_map = mu
            self._rgb[float(settings.rgb_bandwidth_scale)] = ((mu @ mu.T).double(), mu.square().sum(1).double())
        else:
            self.add_rgb_scales(settings.nodes("rgb"))
        self.sq_dist_Z = torch.cdist(Z.double(), Z.double()).square()

    # ------------------------------------------------------------------ coordinates
    def _train_coordinates(self, train) -> tuple[Tensor, Tensor]:
        s = self.settings
        if s.train_rows == "in-sample":
            Y, Z = self.embedding.train_embeddings()
        elif s.train_rows == "depth-out-of-sample":
            Y, _ = self.embedding.train_embeddings()
            Z = self.embedding.global_.transform_leave_one_out()
        else:
            Y, Z = self.embedding.transform_leave_one_out(train)
        if s.depth_features == "raw":
            Z = train.dhog
        return Y, Z

    @property
    def visual_coordinates(self) -> Tensor:
        """The training images' embedded local features ``(n, K, d)`` (the rows of K)."""
        return self._Y

    @property
    def depth_coordinates(self) -> Tensor:
        """The training images' embedded dHOG ``(n, d)`` (or the raw dHOG: the rows of G)."""
        return self._Z

    def rgb_scales(self, computed: bool = False) -> list[float]:
        """The visual scales this stage holds (``computed``: only those whose training kernel is made)."""
        return sorted(k for k, (K, _) in self._rgb.items() if K is not None or not computed)

    def test_coordinates(self, features) -> tuple[Tensor, Tensor]:
        """``features`` embedded out of sample: local coordinates ``(m, K, d)`` and depth ``(m, d)``."""
        return self._test_local(features), self._test_depth(features)

    def _test_local(self, features) -> Tensor:
        """The local features of ``features`` embedded out of sample (the neighbour search: the
        costly half of the test coordinates, made only when a visual pass needs them)."""
        return self.embedding.local_.transform(features.gb, features.keypoints, features.valid)

    def _test_depth(self, features) -> Tensor:
        if self.settings.depth_features == "raw":
            return features.dhog
        return self.embedding.global_.transform(features.dhog)

    def _rff_frequencies(self, Y: Tensor) -> None:
        s = self.settings
        self.frequencies = orthogonal_frequencies(Y.shape[-1], int(s.rff_frequencies), self.sigma_rgb * s.rgb_bandwidth_scale,
                                                  seed=int(s.seed), dtype=Y.dtype, device=Y.device)

    # ------------------------------------------------------------------ scales
    @property
    def rgb_nodes(self) -> Tensor:
        """The scales at which the visual kernel has been computed, sorted."""
        return torch.tensor(sorted(self._rgb), dtype=torch.float64)

    def _check_rgb_scale(self, scale: float) -> None:
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"rgb bandwidth scale must be a positive finite number, got {scale!r}")
        if self.settings.set_kernel == "rff" and not math.isclose(scale, self.settings.rgb_bandwidth_scale, rel_tol=1e-9):
            raise ValueError(f"the rgb kernel exists only at scale {self.settings.rgb_bandwidth_scale} with "
                             f"kernels.set_kernel=rff (its frequencies are drawn for one bandwidth), got {scale}; "
                             "set kernels.set_kernel=exact to select or learn the visual bandwidth")

    def add_rgb_scales(self, scales) -> None:
        """Compute the training visual kernel at every new scale, in one pass over the feature pairs."""
        new = sorted({float(x) for x in scales} - set(self._rgb))
        for x in new:
            self._check_rgb_scale(x)
        if not new or self.settings.set_kernel == "rff":
            return
        if getattr(self, "_Y", None) is None:
            raise ValueError("these ImageKernels were rebuilt for prediction only: no training kernels")
        Y, v = self._Y, self.train_valid
        sig = self.sigma_rgb * torch.tensor(new, dtype=Y.dtype, device=Y.device)
        raw = self._pass(Y, v, new, sig, self._slope)
        for j, x in enumerate(new):
            self._rgb[x] = (raw[j], torch.diagonal(raw[j]).clone())

    def _pass(self, Ya: Tensor, va: Tensor, scales: list, sig: Tensor, slopes: dict) -> Tensor:
        """One pass over the pairs of ``Ya`` and the training sets: the raw visual kernels ``(S, A, n)``
        (float64) at the bandwidths ``sig`` of ``scales``; with ``keep_slopes`` their ``(K, S)`` go to
        ``slopes`` too (where not there already)."""
        Yb = self._Y.to(Ya.device)
        self.passes += 1
        if not self.keep_slopes:
            return set_kernel(Ya, va, Yb, self.train_valid, sig).double()
        K, S = set_kernels_with_slopes(Ya, va, Yb, self.train_valid, sig)
        slopes.update({x: (K[j], S[j]) for j, x in enumerate(scales) if x not in slopes})
        return K.double()

    def _rgb_diag(self, scale: float) -> Tensor:
        """Training self-similarities at ``scale`` (cheap: no pairs between images)."""
        if scale not in self._rgb:
            sig = self.sigma_rgb * scale
            self._rgb[scale] = (None, set_kernel_diag(self._Y, self.train_valid, sig).double())
        return self._rgb[scale][1]

    def depth_gamma(self, depth_scale) -> Tensor:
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

    def _scales(self, rgb_scale, depth_scale):
        """The scales as floats, or as given where a tensor asks for a gradient."""
        s = self.settings
        r = s.rgb_bandwidth_scale if rgb_scale is None else rgb_scale
        d = s.depth_bandwidth_scale if depth_scale is None else depth_scale
        if not (isinstance(r, Tensor) and r.requires_grad):
            r = float(r)
            self._check_rgb_scale(r)
        elif s.set_kernel == "rff":
            raise ValueError("the rff visual kernel has no bandwidth gradient (its frequencies are drawn for one scale)")
        if not (isinstance(d, Tensor) and d.requires_grad):
            d = float(d)
        return r, d

    def _exact_rgb(self, Ya, va, scale: Tensor, slopes: dict, rows_diag: bool = True) -> tuple[Tensor, Tensor | None, Tensor]:
        """Raw visual kernel of ``Ya`` against the training sets, differentiable in ``scale``
        (the gradient of :func:`rgbdpose.kernels.exact_set_kernel`), with both sides'
        self-similarities (None where the normalisation reads none). Its values and bandwidth
        slope are kept in ``slopes``, so a second request at the scale (or a stored one) makes no
        pass over the pairs. ``Ya`` may be a function giving the coordinates, called only when
        they are needed; without ``rows_diag`` the rows' self-similarities are made only where
        the normalisation reads them (cosine, center), else None."""
        sig = self.sigma_rgb * scale.to(self._Y.dtype)
        key = float(scale.detach())
        Yb = self._Y.to(va.device)
        if key in slopes and not Yb.requires_grad:
            raw = kernel_at_bandwidth(*slopes[key], sig).double()
        else:
            Ya = Ya() if callable(Ya) else Ya
            if Ya.requires_grad or Yb.requires_grad:  # a gradient in the coordinates: the full function
                raw = exact_set_kernel(Ya, va, Yb, self.train_valid, sig).double()
            else:
                slopes[key] = set_kernel_with_slope(Ya, va, Yb, self.train_valid, sig.detach())
                self.passes += 1
                raw = kernel_at_bandwidth(*slopes[key], sig).double()
        d_rows = None
        if rows_diag or self.settings.normalize in ("cosine", "center"):
            Ya = Ya() if callable(Ya) else Ya
            d_rows = exact_set_kernel_diag(Ya, va, sig).double()
        d_cols = exact_set_kernel_diag(self._Y, self.train_valid, sig).double().to(va.device)
        return raw, d_rows, d_cols

    def train(self, rgb_scale=None, depth_scale=None) -> tuple[Tensor, Tensor]:
        """Normalised training kernels ``(n, n)`` at the scales (default: the fixed ones), exact at
        any scale; a scale given as a tensor that requires grad gives kernels differentiable in it
        (the visual one through :func:`rgbdpose.kernels.exact_set_kernel`)."""
        r, d = self._scales(rgb_scale, depth_scale)
        if isinstance(r, Tensor):
            raw, diag, _ = self._exact_rgb(self._Y, self.train_valid, r, self._slope)
            if self._rgb.get(float(r.detach()), (None,))[0] is None:
                # kept for later calls without a gradient; a plain pass's values, where one was
                # made, stay (they agree to float rounding), so a later reader sees the same
                # values whichever order the methods (or a stored stage) computed them in
                self._rgb[float(r.detach())] = (raw.detach(), diag.detach())
        else:
            if self._rgb.get(r, (None,))[0] is None:
                self.add_rgb_scales([r])
            raw, diag = self._rgb.get(r, (None, None))
        if raw is None:
            raise ValueError("these ImageKernels were rebuilt for prediction only: no training kernels")
        K = self._normalise(raw, diag, diag, None, "rgb")
        G = self._normalise(torch.exp(-self.sq_dist_Z * self.depth_gamma(d)), None, None, None, "depth")
        return K, G

    @property
    def K(self) -> Tensor:
        return self.train()[0]

    @property
    def G(self) -> Tensor:
        return self.train()[1]

    @property
    def device(self) -> torch.device:
        return self.train_valid.device

    # ------------------------------------------------------------------ test kernels
    def test_memo(self, features) -> tuple[dict, Tensor, Tensor | None, dict]:
        """The memo of ``features``: its raw visual rows by scale, depth distances, local
        coordinates (None until a pass needs them: :meth:`_memo_local`) and the rows' bandwidth
        slopes (seeded from a loaded store when it holds these images)."""
        if self._memo is None or self._memo[0] is not features:
            Zt = self._test_depth(features)
            d2 = torch.cdist(Zt.double(), self._Z.double().to(Zt.device)).square()
            rows, slopes = self._stored_rows(features, d2.device)
            self._memo = [features, rows, d2, None, slopes]  # holding `features` keeps its id from being reused
        return tuple(self._memo[1:])

    def _memo_local(self, features) -> Tensor:
        """The memoised features' local coordinates, embedded out of sample on first use."""
        self.test_memo(features)
        if self._memo[3] is None:
            self._memo[3] = self._test_local(features)
        return self._memo[3]

    def extend_test_rows(self, features, scales) -> tuple[dict, Tensor]:
        """The raw test-vs-train visual kernels and test diagonals at ``scales``, and the depth distances."""
        rows, d2, _, _ = self.test_memo(features)
        # every scale the training kernel has, with the asked ones, in one pass over the pairs
        new = sorted(({float(x) for x in scales} | set(self._rgb)) - set(rows))
        if self.settings.set_kernel == "rff":
            new = new[:1]
        if new:
            Yt = self._memo_local(features)
            if self.settings.set_kernel == "rff":
                mu_t = rff_mean_map(Yt, features.valid, self.frequencies.to(Yt.device))
                rows[new[0]] = ((mu_t @ self.mean_map.to(Yt.device).T).double(), mu_t.square().sum(1).double())
            else:
                sig = self.sigma_rgb * torch.tensor(new, dtype=Yt.dtype, device=Yt.device)
                raw = self._pass(Yt, features.valid, new, sig, self._memo[4])
                dt = set_kernel_diag(Yt, features.valid, sig).double()
                for j, x in enumerate(new):
                    rows[x] = (raw[j], dt[j])
        return rows, d2

    def test(self, features, rgb_scale=None, depth_scale=None) -> tuple[Tensor, Tensor]:
        """Normalised test-vs-train kernels ``(m, n)`` at the scales (default: the fixed ones);
        differentiable in a scale given as a tensor that requires grad, as in :meth:`train`."""
        r, d = self._scales(rgb_scale, depth_scale)
        if isinstance(r, Tensor):
            rows, d2, _, slopes = self.test_memo(features)
            key = float(r.detach())
            rawKt, dt, diag = self._exact_rgb(lambda: self._memo_local(features), features.valid, r, slopes,
                                              rows_diag=key not in rows)
            # the values are those of the plain pass at float(r): kept, so a later call at that
            # scale without a gradient (learned MKL's inner run) does not compute them again
            if key not in rows:
                rows[key] = (rawKt.detach(), dt.detach())
        else:
            rows, d2 = self.extend_test_rows(features, [r])
            rawKt, dt = rows[r]
            diag = self._rgb_diag(r).to(rawKt.device)
        K_train = G_train = None
        if self.settings.normalize == "center":
            K_train, G_train = self.train(r, d)
        Kt = self._normalise(rawKt, dt, diag, K_train, "rgb")
        Gt = torch.exp(-d2 * self.depth_gamma(d).to(d2.device))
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
