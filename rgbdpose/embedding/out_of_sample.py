"""Out-of-sample embedding of a test image's local features, the training embedding held fixed.

For one test image with features ``f_i`` at locations ``x_i`` (i = 1..K, valid only), let
``s_ij = alpha * exp(-||x_i - x_j||^2 / 2 sigma_x^2)`` (i != j) and let ``u_ib`` be the RBF
feature affinity to training node ``b``, kept for the ``n_neighbors`` nearest training nodes
(the same ``sigma_f`` as in training). Minimising (docs/method.md §3, [recon] of Torki &
Elgammal 2010)

    sum_{i,j} s_ij ||y_i - y_j||^2 + sum_i sum_b u_ib ||y_i - yhat_b||^2

over the ordered pairs (i, j) gives, with ``L_s = D_s - S``, the gradient
``4 L_s Y + 2 (D_u Y - U Yhat)``; setting it to zero yields the K x K system

    (2 L_s + D_u) Y = U Yhat,

with ``alpha`` folded into ``S``. It is solved batched over test images with
``torch.linalg.solve``. A row with (numerically) no feature neighbour and no spatial
neighbour would make the system singular, so a small ridge ``ridge * I`` (default 1e-8
relative to the mean diagonal, plus an absolute floor) is added: it pulls such a feature to
0 and changes the others by O(ridge). Invalid slots get an identity row and a zero right-hand
side, so their output is exactly 0.
"""

from __future__ import annotations

import torch
from torch import Tensor

from rgbdpose.profiling import stage

from .graph import knn_search, resolve_bandwidth, spatial_affinity

__all__ = ["embed_out_of_sample"]


def _check_inputs(train_features: Tensor, train_embedding: Tensor, features: Tensor, locations: Tensor,
                  valid: Tensor, sigma_x: float, sigma_f: float, n_neighbors: int) -> float:
    """The checks of :func:`embed_out_of_sample`'s shapes and settings; returns ``sigma_f`` as a float."""
    if train_features.dim() != 2 or train_embedding.dim() != 2 or train_features.shape[0] != train_embedding.shape[0]:
        raise ValueError(
            "expected train_features (M, F) and train_embedding (M, d) with the same M, got "
            f"{tuple(train_features.shape)} and {tuple(train_embedding.shape)}"
        )
    if features.dim() != 3 or features.shape[-1] != train_features.shape[1]:
        raise ValueError(
            f"expected features of shape (B, K, {train_features.shape[1]}), got {tuple(features.shape)}"
        )
    b, k = features.shape[:2]
    if locations.shape != (b, k, 2):
        raise ValueError(f"expected locations of shape ({b}, {k}, 2), got {tuple(locations.shape)}")
    if valid.shape != (b, k) or valid.dtype != torch.bool:
        raise ValueError(f"expected valid as a bool tensor of shape ({b}, {k}), got {valid.dtype} {tuple(valid.shape)}")
    m = train_features.shape[0]
    if not 1 <= n_neighbors <= m:
        raise ValueError(f"expected 1 <= n_neighbors <= {m} (training nodes), got {n_neighbors}")
    if isinstance(sigma_f, str):
        raise ValueError(f"expected sigma_f as the float resolved at training time, got {sigma_f!r}")
    sig_f = resolve_bandwidth(sigma_f, train_features.new_zeros(1), "sigma_f")
    if not float(sigma_x) > 0:
        raise ValueError(f"expected sigma_x > 0, got {sigma_x!r}")
    return sig_f


def _training_neighbours(flat: Tensor, train_features: Tensor, k: int, n_neighbors: int, chunk_elements: int,
                         exclude: tuple[Tensor, Tensor] | None,
                         neighbours: tuple[Tensor, Tensor] | None) -> tuple[Tensor, Tensor]:
    """``(sq_dist, index)``, ``(B*K, n)``: the ``(B*K, F)`` slots' nearest training nodes, searched
    (without the excluded ones) or the given ``neighbours`` checked; ``k`` slots per image."""
    bk, m = flat.shape[0], train_features.shape[0]
    groups = {}
    if exclude is not None:
        image_ids, node_ids = exclude
        if image_ids.shape != (bk // k,) or node_ids.shape != (m,):
            raise ValueError(
                f"expected exclude as image ids ({bk // k},) and training node ids ({m},), got "
                f"{tuple(image_ids.shape)} and {tuple(node_ids.shape)}"
            )
        groups = dict(query_groups=image_ids.to(train_features.device).repeat_interleave(k), database_groups=node_ids.to(train_features.device))
    if neighbours is None:
        return knn_search(flat, train_features, n_neighbors, chunk_elements=chunk_elements, **groups)
    d2, nbr = neighbours
    if d2.shape != (bk, n_neighbors) or nbr.shape != (bk, n_neighbors):
        raise ValueError(f"expected neighbours as two ({bk}, {n_neighbors}) tensors, got {tuple(d2.shape)} "
                         f"and {tuple(nbr.shape)}")
    return d2, nbr


def _system(loc: Tensor, valid: Tensor, du: Tensor, sigma_x: float, alpha: float, ridge: float) -> Tensor:
    """The ``(B, K, K)`` matrix ``2 L_s + D_u`` plus the ridge, identity rows at invalid slots."""
    dtype, dev = du.dtype, du.device
    # Spatial Laplacian within each test image.
    s, _ = spatial_affinity(loc, valid, sigma_x, alpha)
    lap = torch.diag_embed(s.sum(-1)) - s
    sysm = 2.0 * lap + torch.diag_embed(du)
    # Ridge: relative to the mean diagonal of the valid rows, with an absolute floor.
    diag = torch.diagonal(sysm, dim1=-2, dim2=-1)
    nvalid = valid.sum(-1).clamp(min=1).to(dtype)
    scale = (diag.sum(-1) / nvalid).clamp(min=1.0)
    eps = ridge * scale[:, None] + torch.finfo(dtype).tiny ** 0.5
    fill = torch.where(valid, eps, torch.ones((), dtype=dtype, device=dev))
    return sysm + torch.diag_embed(fill)


@stage("out_of_sample")
def embed_out_of_sample(
    train_features: Tensor,
    train_embedding: Tensor,
    features: Tensor,
    locations: Tensor,
    valid: Tensor,
    *,
    sigma_x: float,
    sigma_f: float,
    n_neighbors: int,
    alpha: float = 1.0,
    ridge: float = 1e-8,
    chunk_elements: int = 1 << 22,
    exclude: tuple[Tensor, Tensor] | None = None,
    neighbours: tuple[Tensor, Tensor] | None = None,
) -> Tensor:
    """Embed the local features of test images into a fixed training embedding.

    Args:
        train_features: ``(M, F)`` descriptors of the training nodes.
        train_embedding: ``(M, d)`` their embedding ``Yhat``.
        features: ``(B, K, F)`` test descriptors.
        locations: ``(B, K, 2)`` test keypoint locations (same normalisation as training).
        valid: ``(B, K)`` bool.
        sigma_x: spatial bandwidth (as in training).
        sigma_f: feature bandwidth (the value resolved in training, a float).
        n_neighbors: training neighbours per test feature.
        alpha: weight of the spatial term.
        ridge: relative ridge on the system's diagonal (see the module docstring).
        chunk_elements: memory bound of one kNN distance block.
        exclude: optional ``(image_ids (B,), train_node_ids (M,))``: a feature of image b never
            takes a training node with the same id as a neighbour. With the training images
            themselves as input this embeds each one with itself left out.
        neighbours: the training neighbours if already known, ``(sq_dist (B*K, n), index
            (B*K, n))`` per slot in row-major order, ascending, as the search would return them
            (rows of invalid slots are ignored); None searches.

    Returns:
        ``(B, K, d)`` embedded features, zeros at invalid slots; dtype of ``train_embedding``.

    Raises:
        ValueError: bad shapes or settings.
    """
    sig_f = _check_inputs(train_features, train_embedding, features, locations, valid, sigma_x, sigma_f, n_neighbors)
    b, k = features.shape[:2]
    dtype = train_embedding.dtype
    dev = train_embedding.device
    d = train_embedding.shape[1]
    if b == 0 or k == 0:
        return train_embedding.new_zeros(b, k, d)
    # Invalid slots may hold garbage: replace it before any arithmetic.
    feat = torch.where(valid[..., None], features, torch.zeros((), dtype=features.dtype, device=features.device))
    loc = torch.where(valid[..., None], locations, torch.zeros((), dtype=locations.dtype, device=locations.device)).to(dtype)

    # Feature affinities to the training nodes (kNN), as a weight matrix on the valid rows.
    flat = feat.reshape(b * k, -1).to(train_features.dtype)
    d2, nbr = _training_neighbours(flat, train_features, k, n_neighbors, chunk_elements, exclude, neighbours)
    u = torch.exp(-d2.to(dtype) / (2.0 * sig_f**2)) * valid.reshape(-1, 1).to(dtype)  # (B*K, n)
    du = u.sum(dim=1).reshape(b, k)
    # U Yhat: weighted sum of the neighbours' embeddings.
    rhs = (u[..., None] * train_embedding[nbr]).sum(dim=1).reshape(b, k, d)
    y = torch.linalg.solve(_system(loc, valid, du, sigma_x, alpha, ridge), rhs)
    return torch.where(valid[..., None], y, torch.zeros((), dtype=dtype, device=dev))
