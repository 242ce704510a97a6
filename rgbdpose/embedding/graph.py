"""The local-feature graph of Torki & Elgammal (CVPR 2010), as reconstructed in docs/method.md §3.

Nodes are the valid local features of all training images of a category, in image-major
order (the order of ``valid.nonzero()``). Edges:

* within image ``k``: the spatial affinity ``S^k_ij = exp(-||x_i - x_j||^2 / 2 sigma_x^2)``
  for ``i != j``, weighted by ``alpha``;
* between images ``p != q``: the feature affinity ``U_ij = exp(-||f_i - f_j||^2 / 2 sigma_f^2)``,
  kept only for each node's ``n_neighbors`` nearest nodes of *other* images and symmetrised;
  optionally multiplied by the pose-manifold kernel ``exp(-d(theta_p, theta_q)^2 / 2 sigma_theta^2)``
  (docs/method.md §3: "prior manifold structure" is [paper], this form [recon]).

``A = alpha * blockdiag(S^k) + U``. The two parts have disjoint support.

The k-nearest-neighbour search (:mod:`rgbdpose.embedding.knn`) is either exact, chunked
``torch.cdist`` + ``topk`` so that no ``M x M`` matrix is ever held (M = 27k nodes would need
5.8 GB in float64), or approximate (a faiss HNSW index, CPU) for large graphs, where the exact
search's ``M^2`` cost dominates. On CUDA the exact search serves both settings: faiss-cpu
would copy the features to the CPU and search there, while the exact search's dense ``M^2``
work is what a GPU does best (the faiss GPU build is not used).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from rgbdpose.angles import circular_distance
from rgbdpose.profiling import stage

from .knn import approximate_knn, knn_search

__all__ = [
    "KNN_METHODS",
    "feature_neighbours",
    "knn_search",
    "median",
    "spatial_affinity",
    "local_feature_graph",
    "resolve_bandwidth",
    "symmetrize_edges",
]


#: Neighbour searches of :func:`local_feature_graph`.
KNN_METHODS = ("exact", "approx")


def median(values: Tensor) -> Tensor:
    """The usual median of a 1-d tensor: the mean of the two middle values, as numpy.median
    (``torch.median`` returns the lower one). ``torch.quantile`` takes at most 2^24 elements;
    above that the lower middle value is used. The median bandwidth heuristics use this.

    Example:
        >>> float(median(torch.tensor([4.0, 1.0, 3.0, 2.0])))
        2.5
    """
    return torch.quantile(values, 0.5) if values.numel() <= (1 << 24) else values.median()


def spatial_affinity(locations: Tensor, valid: Tensor, sigma_x: float, alpha: float = 1.0) -> tuple[Tensor, Tensor]:
    """The intra-image spatial affinity of keypoints, batched over images.

    ``alpha * exp(-||x_i - x_j||^2 / 2 sigma_x^2)`` between the valid keypoints ``i != j`` of
    each image (Torki & Elgammal 2010, the within-image term of the local-feature graph; the
    out-of-sample system uses the same term for a test image).

    Args:
        locations: ``(n, K, 2)`` keypoint locations, in the dtype of the result.
        valid: ``(n, K)`` bool.
        sigma_x: the spatial bandwidth, in the units of ``locations``.
        alpha: the weight of the term.

    Returns:
        ``(s, pair)``: the ``(n, K, K)`` affinities (0 off ``pair``) and the bool mask of the
        valid pairs ``i != j``.
    """
    k = valid.shape[1]
    d2x = (locations[:, :, None, :] - locations[:, None, :, :]).square().sum(-1)
    eye = torch.eye(k, dtype=torch.bool, device=locations.device)
    pair = valid[:, :, None] & valid[:, None, :] & ~eye
    s = torch.exp(-d2x / (2.0 * float(sigma_x) ** 2)) * float(alpha)
    return torch.where(pair, s, torch.zeros((), dtype=s.dtype, device=s.device)), pair


def resolve_bandwidth(sigma, distances: Tensor, name: str) -> float:
    """A float bandwidth, or the median of ``distances`` (not squared) for ``"median"``."""
    if isinstance(sigma, str):
        if sigma != "median":
            raise ValueError(f"expected {name} as a positive float or 'median', got {sigma!r}")
        d = distances[torch.isfinite(distances)]
        if d.numel() == 0:
            raise ValueError(f"cannot take the median heuristic for {name}: no finite distances")
        val = float(median(d).item())
        if not val > 0:
            # All neighbours coincide: fall back to the mean, then to 1 so the RBF stays defined.
            val = float(d.mean().item()) or 1.0
        return val
    val = float(sigma)
    if not (val > 0 and math.isfinite(val)):
        raise ValueError(f"expected {name} > 0, got {sigma!r}")
    return val


def symmetrize_edges(rows: Tensor, cols: Tensor, vals: Tensor, n: int, mode: str = "max") -> Tensor:
    """Symmetric sparse ``(n, n)`` COO matrix from directed edges ``(rows -> cols, vals)``.

    ``mode="max"``: ``W_ij = max(w_ij, w_ji)``, i.e. the union of both kNN lists (an edge is
    kept if either end has the other among its neighbours). ``mode="mean"``:
    ``W = (W_dir + W_dir^T) / 2``, so one-sided edges get half weight. Duplicated directed edges
    must not occur (kNN lists never repeat an index).
    """
    if mode not in ("max", "mean"):
        raise ValueError(f"expected symmetrize in ('max', 'mean'), got {mode!r}")
    r = torch.cat([rows, cols])
    c = torch.cat([cols, rows])
    v = torch.cat([vals, vals])
    if mode == "mean":
        return torch.sparse_coo_tensor(torch.stack([r, c]), 0.5 * v, (n, n), check_invariants=False).coalesce()
    key = r * n + c
    uniq, inv = torch.unique(key, return_inverse=True)
    w = torch.zeros(uniq.shape[0], dtype=v.dtype, device=v.device)
    w = w.scatter_reduce(0, inv, v, reduce="amax", include_self=False)
    idx = torch.stack([torch.div(uniq, n, rounding_mode="floor"), uniq % n])
    return torch.sparse_coo_tensor(idx, w, (n, n), is_coalesced=True, check_invariants=False)


def _check_inputs(features: Tensor, locations: Tensor, valid: Tensor, poses: Tensor | None) -> None:
    for name, t in (("features", features), ("locations", locations), ("valid", valid)):
        if not isinstance(t, Tensor):
            raise TypeError(f"expected {name} as a torch.Tensor, got {type(t).__name__}")
    if features.dim() != 3:
        raise ValueError(f"expected features of shape (n_img, K, F), got {tuple(features.shape)}")
    n_img, k = features.shape[:2]
    if locations.shape != (n_img, k, 2):
        raise ValueError(f"expected locations of shape ({n_img}, {k}, 2), got {tuple(locations.shape)}")
    if valid.shape != (n_img, k) or valid.dtype != torch.bool:
        raise ValueError(f"expected valid as a bool tensor of shape ({n_img}, {k}), got {valid.dtype} {tuple(valid.shape)}")
    if not features.dtype.is_floating_point:
        raise TypeError(f"expected floating-point features, got {features.dtype}")
    if not torch.isfinite(features[valid]).all() or not torch.isfinite(locations[valid]).all():
        raise ValueError("expected finite features and locations at valid keypoints, got NaN or Inf")
    if poses is not None:
        if not isinstance(poses, Tensor) or poses.shape != (n_img,):
            got = tuple(poses.shape) if isinstance(poses, Tensor) else type(poses).__name__
            raise ValueError(f"expected poses as a tensor of shape ({n_img},) in degrees, got {got}")


def _check_neighbour_count(valid: Tensor, n_neighbors: int) -> None:
    """``1 <= n_neighbors <=`` the fewest valid nodes of the other images."""
    m, counts = int(valid.sum()), valid.sum(dim=1)
    max_other = int((m - counts).min().item()) if valid.shape[0] else 0
    if not 1 <= n_neighbors <= max_other:
        raise ValueError(
            f"expected 1 <= n_neighbors <= {max_other} (the fewest valid nodes in other images), got {n_neighbors}"
        )


def feature_neighbours(features: Tensor, valid: Tensor, n_neighbors: int, *, knn: str = "exact", seed: int = 0,
                       chunk_elements: int = 1 << 22, blocks: Tensor | None = None):
    """The feature part's search of :func:`local_feature_graph`: each valid node's ``n_neighbors``
    nearest valid nodes of *other* images, ``(sq_dist (M, k), index (M, k))`` in node order.

    With ``blocks`` (``(n_img,)`` a label per image, e.g. its held-out fold) the exact search
    also keeps each node's nearest nodes within every block
    (:class:`rgbdpose.embedding.knn.BlockNeighbours`), so that the folds' graphs and their
    held-out images' out-of-sample neighbours need no search of their own; it returns
    ``((sq_dist, index), BlockNeighbours or None)`` (None under the approximate search).
    """
    if knn not in KNN_METHODS:
        raise ValueError(f"expected knn in {KNN_METHODS}, got {knn!r}")
    _check_neighbour_count(valid, n_neighbors)
    node_img, node_kp = valid.nonzero(as_tuple=True)
    f = features[node_img, node_kp]
    with stage("knn"):
        if knn == "exact" or f.is_cuda:
            if blocks is not None:
                return knn_search(f, f, n_neighbors, node_img, node_img, chunk_elements=chunk_elements,
                                  database_blocks=blocks.to(node_img.device)[node_img])
            found = knn_search(f, f, n_neighbors, node_img, node_img, chunk_elements=chunk_elements)
        else:
            found = approximate_knn(f, n_neighbors, node_img, seed=seed)
    return (found, None) if blocks is not None else found


def _check_settings(sigma_x, alpha, knn: str, sigma_theta) -> None:
    """The checks of :func:`local_feature_graph`'s bandwidths, weight and search."""
    if not float(sigma_x) > 0:
        raise ValueError(f"expected sigma_x > 0, got {sigma_x!r}")
    if not float(alpha) >= 0:
        raise ValueError(f"expected alpha >= 0, got {alpha!r}")
    if knn not in KNN_METHODS:
        raise ValueError(f"expected knn in {KNN_METHODS}, got {knn!r}")
    if sigma_theta is not None and not float(sigma_theta) > 0:
        raise ValueError(f"expected sigma_theta > 0 or None, got {sigma_theta!r}")


def _spatial_edges(locations: Tensor, valid: Tensor, node_img: Tensor, node_kp: Tensor, sigma_x: float,
                   alpha: float, device) -> tuple[Tensor, Tensor, Tensor]:
    """The within-image edges ``(rows, cols, vals)`` between global node ids (the ids on ``device``)."""
    n_img, k_max = valid.shape
    # Global node id of each (image, keypoint) slot; -1 at invalid slots.
    slot_id = torch.full((n_img, k_max), -1, dtype=torch.long, device=device)
    slot_id[node_img, node_kp] = torch.arange(node_img.shape[0], device=device)
    # Batched over images on the (n_img, K, K) block (45 x 45 per image).
    s, pair_ok = spatial_affinity(locations, valid, sigma_x, alpha)
    bi, pi, pj = pair_ok.nonzero(as_tuple=True)
    return slot_id[bi, pi], slot_id[bi, pj], s[bi, pi, pj]


def _feature_edges(features: Tensor, valid: Tensor, m: int, n_neighbors: int, sigma_f, symmetrize: str, knn: str,
                   seed: int, chunk_elements: int, neighbours: tuple[Tensor, Tensor] | None) -> tuple[Tensor, float]:
    """The feature part, kNN among nodes of other images: the symmetric sparse ``U`` and the resolved ``sigma_f``."""
    if neighbours is None:
        d2f, nbr = feature_neighbours(features, valid, n_neighbors, knn=knn, seed=seed, chunk_elements=chunk_elements)
    else:
        d2f, nbr = neighbours
        if d2f.shape != (m, n_neighbors) or nbr.shape != (m, n_neighbors):
            raise ValueError(f"expected neighbours as two ({m}, {n_neighbors}) tensors, got {tuple(d2f.shape)} and "
                             f"{tuple(nbr.shape)}")
    sig_f = resolve_bandwidth(sigma_f, d2f.sqrt(), "sigma_f")
    u_rows = torch.arange(m, device=features.device).repeat_interleave(n_neighbors)
    u_cols = nbr.reshape(-1)
    u_vals = torch.exp(-d2f.reshape(-1) / (2.0 * sig_f**2))
    return symmetrize_edges(u_rows, u_cols, u_vals, m, mode=symmetrize), sig_f


def _pose_prior(u: Tensor, node_pose: Tensor, sigma_theta: float) -> Tensor:
    """The coalesced sparse ``u`` times the pose kernel of its edges' ends (``node_pose`` in degrees)."""
    ui = u.indices()
    dth = circular_distance(node_pose[ui[0]] - node_pose[ui[1]])
    return torch.sparse_coo_tensor(
        ui, u.values() * torch.exp(-dth.square() / (2.0 * float(sigma_theta) ** 2)), u.shape, is_coalesced=True,
        check_invariants=False
    )


@stage("graph")
def local_feature_graph(
    features: Tensor,
    locations: Tensor,
    valid: Tensor,
    poses: Tensor | None = None,
    *,
    sigma_x: float,
    sigma_f="median",
    n_neighbors: int = 10,
    alpha: float = 1.0,
    sigma_theta: float | None = None,
    symmetrize: str = "max",
    chunk_elements: int = 1 << 22,
    knn: str = "exact",
    seed: int = 0,
    return_sigma_f: bool = False,
    neighbours: tuple[Tensor, Tensor] | None = None,
):
    """Sparse affinity over all valid local features of the training images.

    Args:
        features: ``(n_img, K, F)`` local descriptors (e.g. GB, F = 204).
        locations: ``(n_img, K, 2)`` keypoint locations, normalised to [0, 1] by the crop size.
        valid: ``(n_img, K)`` bool; invalid (padded) keypoints never enter the graph.
        poses: ``(n_img,)`` poses in degrees, or None (no pose prior).
        sigma_x: spatial bandwidth, in the units of ``locations``.
        sigma_f: feature bandwidth, a float or ``"median"`` (the median of the kNN distances,
            not squared, over all directed kNN edges).
        n_neighbors: nearest nodes of *other* images kept per node.
        alpha: weight of the spatial (within-image) part.
        sigma_theta: pose-prior bandwidth in degrees; used only when ``poses`` is given.
            None disables the prior.
        symmetrize: ``"max"`` (default: union of the kNN lists) or ``"mean"`` (see
            :func:`symmetrize_edges`).
        chunk_elements: memory bound of one kNN distance block (elements).
        knn: ``"exact"`` (chunked brute force, O(M^2)) or ``"approx"``
            (:func:`rgbdpose.embedding.knn.approximate_knn`, faiss HNSW, about O(M log M);
            recall 0.996 on the GB features of a protocol-sized category, see
            docs/embedding.md). On CUDA both are the exact search.
        seed: seeds the approximate search (its insertion order).
        return_sigma_f: also return the resolved ``sigma_f`` float.
        neighbours: the feature part's neighbours if already known, ``(sq_dist (M, k),
            index (M, k))`` as :func:`feature_neighbours` returns them (e.g. a fold's, from
            :class:`rgbdpose.embedding.knn.BlockNeighbours`); None searches.

    Returns:
        ``(M, M)`` symmetric coalesced sparse COO affinity, zero diagonal, dtype of
        ``features``, on its device; M = ``valid.sum()``. With ``return_sigma_f``,
        ``(affinity, sigma_f)``.

    Raises:
        ValueError: bad shapes, non-finite values, or too few nodes for ``n_neighbors``.
    """
    _check_inputs(features, locations, valid, poses)
    _check_settings(sigma_x, alpha, knn, sigma_theta)
    device, dtype = features.device, features.dtype
    node_img, node_kp = valid.nonzero(as_tuple=True)
    m = node_img.shape[0]
    _check_neighbour_count(valid, n_neighbors)
    s_rows, s_cols, s_vals = _spatial_edges(locations.to(dtype), valid, node_img, node_kp, sigma_x, alpha, device)

    u, sig_f = _feature_edges(features, valid, m, n_neighbors, sigma_f, symmetrize, knn, seed, chunk_elements,
                              neighbours)
    if poses is not None and sigma_theta is not None:
        u = _pose_prior(u, poses.to(device=device, dtype=dtype)[node_img], sigma_theta)

    ui = u.indices()
    idx = torch.cat([torch.stack([s_rows, s_cols]), ui], dim=1)
    vals = torch.cat([s_vals, u.values()])
    a = torch.sparse_coo_tensor(idx, vals, (m, m), check_invariants=False).coalesce()
    if return_sigma_f:
        return a, sig_f
    return a
