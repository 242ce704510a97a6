"""The dHOG eigenmap as a differentiable function: affinity, eigenmap and out-of-sample map on tensors.

:class:`rgbdpose.embedding.GlobalEmbedding` computes the depth branch's embedding with a float
bandwidth and no gradient. These functions compute the same quantities with the bandwidth (and
the descriptors) as tensors in the graph, for learning the depth branch end to end (n <= ~1000
training images, so the dense eigensolver is cheap):

* :func:`image_affinity`: ``W_pq = exp(-||x_p - x_q||^2 / 2 sigma^2)`` for ``p != q``, 0 on
  the diagonal, optionally times the pose kernel ``exp(-d(theta_p, theta_q)^2 / 2 sigma_theta^2)``
  (the dense graph of ``GlobalEmbedding``, docs/method.md §3);
* :func:`dense_eigenmap`: the Laplacian eigenmap of ``W`` (Belkin & Niyogi 2003), ``Y =
  D^{-1/2} V`` with ``V`` the eigenvectors of ``I - D^{-1/2} W D^{-1/2}`` after the trivial one,
  through :func:`rgbdpose.embedding.subspace.subspace_eigh`, whose backward divides only by the
  gaps between kept and discarded eigenvalues;
* :func:`weighted_mean_out_of_sample`: a new image's coordinates are the affinity-weighted
  mean of the training coordinates, ``softmax_b(-||x - x_b||^2 / 2 sigma^2) @ Y`` (the [recon]
  extension ``GlobalEmbedding.transform`` uses).

Which gradients are exact: ``subspace_eigh`` gives the gradient of any function of the kept
*subspace*, i.e. of ``Y Y^T``. Distances between rows of ``Y`` and of the out-of-sample
coordinates (an isotropic RBF on them, the depth kernel G) depend on ``Y`` only through
``Y Y^T``, so their gradient is exact and finite where kept eigenvalues coincide. A function of
single columns (an ARD kernel with one bandwidth per eigenvector, or one coordinate) is not a
function of the subspace; its gradient through this eigenmap lacks the terms between kept
eigenvectors (see :func:`rgbdpose.embedding.subspace.subspace_eigh`). The end-to-end depth
branch therefore keeps an isotropic G.
"""

from __future__ import annotations

import torch
from torch import Tensor

from rgbdpose.angles import circular_distance
from rgbdpose.distances import scaled_sq_dist

from .eigenmaps import deterministic_sign
from .graph import median
from .subspace import subspace_eigh

__all__ = ["image_affinity", "dense_eigenmap", "weighted_mean_out_of_sample", "median_distance"]


def _check_x(x: Tensor, name: str) -> None:
    if not isinstance(x, Tensor) or x.dim() != 2 or not x.dtype.is_floating_point:
        got = f"{x.dtype} {tuple(x.shape)}" if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f"expected {name} as a floating tensor of shape (n, D), got {got}")


def median_distance(x: Tensor) -> Tensor:
    """The median of the pairwise distances ``||x_p - x_q||``, ``p < q`` (numpy's median convention).

    The median heuristic of :func:`rgbdpose.kernels.median_heuristic` (for up to 2000 rows, where
    that one takes every pair), but not detached: differentiable almost everywhere in ``x``
    (through the one or two middle distances), so a bandwidth set from coordinates that are
    themselves learned moves with them.
    """
    _check_x(x, "x")
    n = x.shape[0]
    if n < 2:
        raise ValueError(f"expected at least 2 rows, got {n}")
    iu = torch.triu_indices(n, n, offset=1, device=x.device)
    d2 = scaled_sq_dist(x, x)[iu[0], iu[1]]
    # the floor keeps sqrt differentiable at a duplicate pair
    return median(d2.clamp_min(torch.finfo(x.dtype).tiny).sqrt())


def image_affinity(x: Tensor, sigma: Tensor | float, poses: Tensor | None = None, sigma_theta: float = 30.0) -> Tensor:
    """Dense RBF affinity between images, zero diagonal, differentiable in ``x`` and ``sigma``.

    Args:
        x: ``(n, D)`` one descriptor per image (dHOG).
        sigma: bandwidth, a positive float or a scalar tensor.
        poses: ``(n,)`` poses in degrees for the pose prior, or None.
        sigma_theta: the prior's bandwidth in degrees.

    Returns:
        ``(n, n)`` symmetric, in ``x``'s dtype.
    """
    _check_x(x, "x")
    d2 = scaled_sq_dist(x, x)
    w = torch.exp(-d2 / (2.0 * sigma * sigma))
    if poses is not None:
        th = poses.to(dtype=x.dtype, device=x.device)
        w = w * torch.exp(-circular_distance(th[:, None] - th[None, :]).square() / (2.0 * float(sigma_theta) ** 2))
    eye = torch.eye(x.shape[0], dtype=torch.bool, device=x.device)
    w = torch.where(eye, torch.zeros((), dtype=w.dtype, device=w.device), w)
    return 0.5 * (w + w.T)


def dense_eigenmap(w: Tensor, n_components: int, backward: str = "subspace") -> tuple[Tensor, Tensor]:
    """Laplacian eigenmap of a dense affinity, differentiable through the kept subspace.

    The same embedding as :func:`rgbdpose.embedding.laplacian_eigenmaps` with
    ``solver="eigh"`` (``Y^T D Y = I``, the trivial eigenvector dropped, each column's
    largest-magnitude entry positive), but its backward is
    :func:`rgbdpose.embedding.subspace.subspace_eigh`'s.

    Args:
        w: ``(n, n)`` symmetric non-negative affinity with zero diagonal and positive degrees.
        n_components: ``d``, ``1 <= d < n``.
        backward: ``"subspace"`` (:func:`rgbdpose.embedding.subspace.subspace_eigh`) or
            ``"eigh"`` (``torch.linalg.eigh``'s own backward, every eigenvector separately: inf
            or NaN where two kept eigenvalues coincide; for comparison).

    Returns:
        ``(Y (n, d), eigenvalues (d,))`` in ``w``'s dtype.
    """
    if backward not in ("subspace", "eigh"):
        raise ValueError(f"expected backward 'subspace' or 'eigh', got {backward!r}")
    if w.dim() != 2 or w.shape[0] != w.shape[1]:
        raise ValueError(f"expected a square affinity (n, n), got {tuple(w.shape)}")
    n = w.shape[0]
    if isinstance(n_components, bool) or not isinstance(n_components, int) or not 1 <= n_components < n:
        raise ValueError(f"expected 1 <= n_components < n = {n}, got {n_components!r}")
    deg = w.sum(1)
    if not bool((deg > 0).all()):
        raise ValueError("expected every image to have a positive degree in the affinity")
    dinv = deg.rsqrt()
    m = torch.eye(n, dtype=w.dtype, device=w.device) - dinv[:, None] * w * dinv[None, :]
    m = 0.5 * (m + m.T)
    if backward == "subspace":
        lam, v = subspace_eigh(m, n_components, skip=1)
    else:
        evals, evecs = torch.linalg.eigh(m)
        lam, v = evals[1 : n_components + 1], evecs[:, 1 : n_components + 1]
    # the sign is piecewise constant in w: it carries no gradient and leaves the subspace as it is
    return deterministic_sign(dinv[:, None] * v), lam


def weighted_mean_out_of_sample(x_new: Tensor, x_train: Tensor, y_train: Tensor, sigma: Tensor | float,
                                oos_neighbors: int | None = None) -> Tensor:
    """Coordinates of new images: the affinity-weighted mean of the training coordinates.

    ``softmax_b(-||x - x_b||^2 / 2 sigma^2)`` over the training images (or over the
    ``oos_neighbors`` most similar ones) times ``y_train``: ``GlobalEmbedding.transform``'s
    formula, differentiable in all inputs (the neighbour choice is piecewise constant).

    Args:
        x_new: ``(m, D)``.
        x_train: ``(n, D)``.
        y_train: ``(n, d)``.
        sigma: the graph's bandwidth.
        oos_neighbors: None (every training image) or an int (``GlobalEmbedding``'s ``oos_neighbors``).

    Returns:
        ``(m, d)``.
    """
    _check_x(x_new, "x_new")
    _check_x(x_train, "x_train")
    if x_new.shape[1] != x_train.shape[1] or y_train.shape[0] != x_train.shape[0]:
        raise ValueError(f"expected x_new (m, {x_train.shape[1]}) and y_train ({x_train.shape[0]}, d), got "
                         f"{tuple(x_new.shape)} and {tuple(y_train.shape)}")
    logits = -scaled_sq_dist(x_new.to(x_train.dtype), x_train) / (2.0 * sigma * sigma)
    if oos_neighbors is not None:
        top = logits.topk(min(int(oos_neighbors), logits.shape[1]), dim=1)
        return (torch.softmax(top.values, 1)[..., None] * y_train[top.indices]).sum(1)
    return torch.softmax(logits, 1) @ y_train
