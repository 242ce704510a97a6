"""Nearest-neighbour search for the local-feature graph: exact (chunked torch) and approximate (faiss).

The exact search (:func:`knn_search`) compares every query with every database row, so its
cost grows as ``M^2`` in the number of nodes. :func:`approximate_knn` is the sub-quadratic
path for large graphs: an HNSW graph index of faiss (Malkov & Yashunin, "Efficient and robust
approximate nearest neighbor search using Hierarchical Navigable Small World graphs", TPAMI
2020; faiss: Johnson, Douze & Jégou, "Billion-scale similarity search with GPUs", IEEE Trans.
Big Data 2019), built and searched in about ``O(M log M)``. faiss is an optional dependency
(``pip install 'rgbdpose[fast]'``); without it ``knn=approx`` stops with :data:`FAISS_MISSING`.

Both return the exact squared distances of the pairs they select, in the input dtype.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["BlockNeighbours", "FAISS_MISSING", "approximate_knn", "knn_recall", "knn_search", "require_faiss", "smallest_k"]


def knn_search(
    queries: Tensor,
    database: Tensor,
    n_neighbors: int,
    query_groups: Tensor | None = None,
    database_groups: Tensor | None = None,
    chunk_elements: int = 1 << 22,
    search_dtype: torch.dtype | None = torch.float32,
    database_blocks: Tensor | None = None,
):
    """Exact k nearest neighbours by Euclidean distance, chunked over the queries.

    Args:
        queries: ``(Q, F)``.
        database: ``(N, F)``.
        n_neighbors: ``k``; ``1 <= k <=`` the number of eligible database rows.
        query_groups: ``(Q,)`` int group ids (e.g. image index); with ``database_groups``,
            neighbours of the same group are excluded.
        database_groups: ``(N,)`` int group ids.
        chunk_elements: bound on the elements of one ``(chunk, N)`` distance block.
        search_dtype: dtype of the neighbour *search* (float32 by default: twice as fast as
            float64 on CPU); the returned distances are recomputed exactly in the input dtype
            for the selected pairs. None searches in the input dtype. Near-ties closer than
            float32 precision may pick a different (equally near) neighbour.
        database_blocks: ``(N,)`` int block label per database row (e.g. the held-out fold of
            its image): also keep every query's ``k`` nearest rows *within each block*, from
            the same distances (see :class:`BlockNeighbours`).

    Returns:
        ``(sq_dist (Q, k), index (Q, k))``: squared distances (ascending) and database indices;
        with ``database_blocks``, ``((sq_dist, index), BlockNeighbours)``. The first pair is
        the same either way.
    """
    q, n = queries.shape[0], database.shape[0]
    chunk = max(1, int(chunk_elements // max(n, 1)))
    out_d, out_i = [], []
    sdt = search_dtype if search_dtype is not None and queries.dtype.is_floating_point else queries.dtype
    qsearch, dsearch = queries.to(sdt), database.to(sdt)
    if database_blocks is not None:
        if database_blocks.shape != (n,):
            raise ValueError(f"expected database_blocks of shape ({n},), got {tuple(database_blocks.shape)}")
        blocks = [(b, _as_range(torch.nonzero(database_blocks == b).flatten()))
                  for b in torch.unique(database_blocks).tolist()]
        per_block = {b: ([], [], [], []) for b, _ in blocks}
    spans = _group_spans(database_groups) if query_groups is not None and database_groups is not None else None
    daug = _augmented(dsearch, database_side=True)
    for s in range(0, q, chunk):
        d2 = _search_sq_dist(qsearch[s : s + chunk], daug)
        if query_groups is not None and database_groups is not None:
            d2 = _exclude_own_group(d2, query_groups[s : s + chunk], database_groups, spans)
        if database_blocks is None:
            _, ind = smallest_k(d2, n_neighbors)
        else:
            cand_d, cand_i = [], []
            for b, cols in blocks:
                part = d2[:, cols] if isinstance(cols, slice) else d2.index_select(1, cols)
                kb = min(n_neighbors, part.shape[1])
                # each block's k + 1 smallest: its own k, and the candidates of the full row's k + 1
                dist, j = _smallest_values(part, kb + 1)
                cand_d.append(dist)
                cand_i.append(j + cols.start if isinstance(cols, slice) else cols[j])
                dist, j = _settle(part, dist, j, kb) if dist.shape[1] > kb else (dist, j)
                ids = j + cols.start if isinstance(cols, slice) else cols[j]
                bv, bi, order = _exact_sorted(queries[s : s + chunk], database, ids, return_order=True)
                per_block[b][0].append(bv)
                per_block[b][1].append(bi)
                per_block[b][2].append(dist.gather(1, order))
                per_block[b][3].append(torch.isfinite(dist).all(1) & (dist.shape[1] == n_neighbors))
            # the blocks cover every row, so the k + 1 nearest of all are among the blocks' k + 1
            cand_d = torch.cat(cand_d, 1)
            if cand_d.shape[1] > n_neighbors:
                top, pick = torch.topk(cand_d, n_neighbors + 1, dim=1, largest=False)
                _, ind = _settle(d2, top, torch.cat(cand_i, 1).gather(1, pick), n_neighbors)
            else:
                _, ind = torch.topk(d2, n_neighbors, dim=1, largest=False)
        val, ind = _exact_sorted(queries[s : s + chunk], database, ind)
        out_d.append(val)
        out_i.append(ind)
    found = (torch.cat(out_d), torch.cat(out_i))
    if database_blocks is None:
        return found
    return found, BlockNeighbours(database_blocks, *({b: torch.cat(v[f]) for b, v in per_block.items()} for f in range(4)))


#: :func:`smallest_k`'s segments: this many columns a segment, and plain ``torch.topk`` on rows
#: narrower than :data:`_TOPK_PLAIN_BELOW` (``benchmarks/knn_selection.py``: 310 x 13 500 float32
#: rows, one thread, 3.8 ms against torch.topk's 8.7).
_TOPK_SEGMENT = 8
_TOPK_PLAIN_BELOW = 1024


def smallest_k(d: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """``torch.topk(d, k, dim=1, largest=False)`` of ``d (R, N)``, selected in a fraction of its time.

    The same values, and the same entries in the same order: a row with two equal values among its
    ``k + 1`` smallest (torch.topk's choice and order among tied entries are its own, not a rule)
    is handed to torch.topk itself; every other row has one set of ``k`` smallest entries with
    distinct values, found by :func:`_smallest_values`, in one ascending order. ``d`` holds no NaN
    (squared distances; +inf, an excluded pair, is fine).
    """
    r, n = d.shape
    if n <= k:
        return torch.topk(d, k, dim=1, largest=False)
    return _settle(d, *_smallest_values(d, k + 1), k)


def _settle(d: Tensor, val: Tensor, ind: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The ``k`` smallest of each row from its ``k + 1`` smallest ``(val, ind)``, ascending; rows
    with a tie among them are selected by torch.topk on the row (see :func:`smallest_k`)."""
    tie = (val[:, 1:] == val[:, :-1]).any(1)
    val, ind = val[:, :k], ind[:, :k]
    if bool(tie.any()):
        rows = tie.nonzero().flatten()
        tv, ti = torch.topk(d.index_select(0, rows), k, dim=1, largest=False)
        val, ind = val.index_put((rows,), tv), ind.index_put((rows,), ti)
    return val, ind


def _smallest_values(d: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The ``k`` smallest values of each row of ``d (R, N)``, ascending, and entries that hold them
    (any of several tied ones).

    torch.topk selects row by row at a few nanoseconds an entry. Here the columns are dealt into
    ``N // s`` strided segments (column ``c`` into segment ``c mod (N // s)``, so the segments'
    minima are ``s - 1`` elementwise minimums of contiguous rows); the ``k`` smallest minima are
    found the same way, recursively; and the values are selected among the ``k`` segments they
    name, plus the ``N mod s`` columns left over. The values are exact: were fewer than ``k``
    candidates at or below the row's ``k``-th smallest value ``v``, some entry at or below ``v``
    would lie in a segment not chosen, and each of the ``k`` chosen segments would have its
    minimum at or below that entry: ``k`` candidates at or below ``v``.
    """
    r, n = d.shape
    nseg = n // _TOPK_SEGMENT
    if n < _TOPK_PLAIN_BELOW or 2 * k * _TOPK_SEGMENT >= n:
        return torch.topk(d, min(k, n), dim=1, largest=False)
    main = nseg * _TOPK_SEGMENT
    minima = d[:, :main].reshape(r, _TOPK_SEGMENT, nseg).amin(1)
    _, seg = _smallest_values(minima, k)
    step = torch.arange(_TOPK_SEGMENT, device=d.device) * nseg
    cols = (seg[:, :, None] + step).reshape(r, k * _TOPK_SEGMENT)
    if main < n:
        cols = torch.cat([cols, torch.arange(main, n, device=d.device).expand(r, n - main)], 1)
    val, j = torch.topk(d.gather(1, cols), k, dim=1, largest=False)
    return val, cols.gather(1, j)


def _augmented(x: Tensor, database_side: bool) -> Tensor:
    """``x`` with two columns appended so that one matrix product gives squared distances:
    ``[-2x, |x|^2, 1]`` for queries, ``[x, 1, |x|^2]`` for the database. The same construction,
    in the same order, as ``torch.cdist``'s matrix-product path (ATen's ``_euclidean_dist``), so
    the products are the ones ``cdist`` squares its roots from."""
    sq = x.pow(2).sum(-1, keepdim=True)
    one = torch.ones_like(sq)
    return torch.cat([x, one, sq], -1) if database_side else torch.cat([x.mul(-2), sq, one], -1)


def _search_sq_dist(queries: Tensor, database_aug: Tensor) -> Tensor:
    """``(Q, N)`` squared Euclidean distances for the neighbour search, clamped at 0.

    ``torch.cdist`` would take their square roots, a monotone map, so the ``k`` smallest are the
    same rows; skipping the root, and building the database's augmented matrix once per search
    instead of once per chunk, makes a chunk about a quarter cheaper (docs/benchmarks.md).
    ``cdist(q, d) == _search_sq_dist(q, _augmented(d, True)).sqrt()`` bit for bit (tested)."""
    return (_augmented(queries, database_side=False) @ database_aug.mT).clamp_min_(0)


def _as_range(cols: Tensor):
    """``cols`` (ascending ids) as a ``slice`` when they are one contiguous run, else unchanged: a
    column slice of the distance block is a view, where ``index_select`` copies it."""
    if cols.numel() and int(cols[-1]) - int(cols[0]) + 1 == cols.numel():
        return slice(int(cols[0]), int(cols[-1]) + 1)
    return cols


def _group_spans(groups: Tensor) -> dict | None:
    """``{group: (first, stop)}`` when every group's rows are one contiguous run (the graph's nodes
    come image by image), else None."""
    if groups.numel() == 0:
        return None
    change = torch.nonzero(groups[1:] != groups[:-1]).flatten() + 1
    starts = torch.cat([change.new_zeros(1), change]).tolist()
    stops = starts[1:] + [groups.numel()]
    labels = groups[starts].tolist()
    if len(set(labels)) != len(labels):  # a group in more than one run
        return None
    return dict(zip(labels, zip(starts, stops)))


def _exclude_own_group(d2: Tensor, q_groups: Tensor, db_groups: Tensor, spans: dict | None) -> Tensor:
    """``d2`` with +inf where a query and a database row share a group. With ``spans`` (contiguous
    database groups) the same entries are set by slices, query group by query group, instead of
    through a dense ``(chunk, N)`` mask; the values are the same either way."""
    if spans is None:
        return d2.masked_fill(q_groups[:, None] == db_groups[None, :], float("inf"))
    change = torch.nonzero(q_groups[1:] != q_groups[:-1]).flatten() + 1
    starts = torch.cat([change.new_zeros(1), change]).tolist()
    stops = starts[1:] + [q_groups.numel()]
    for a, b, g in zip(starts, stops, q_groups[starts].tolist()):
        span = spans.get(g)
        if span is not None:
            d2[a:b, span[0]:span[1]] = float("inf")
    return d2


@dataclass(frozen=True)
class BlockNeighbours:
    """Every query's ``k`` nearest database rows within each block of the database, from one search.

    Made by :func:`knn_search` with ``database_blocks``. A search restricted to the rows of some
    blocks (a held-out fold's training part, its graph or its held-out images' out-of-sample
    neighbours) is then a lookup: within one block the lists are what :func:`knn_search` on that
    block's rows would return (the same exact distances; an equally near neighbour may differ where
    two float32 distances tie); across blocks the union's ``k`` nearest are among the blocks'.

    Attributes:
        blocks: ``(N,)`` block label of each database row.
        sq_dist: label -> ``(Q, k)`` exact squared distances, ascending.
        index: label -> ``(Q, k)`` database indices.
        search_dist: label -> ``(Q, k)`` the search's own (float32) squared distances of those rows,
            by which :meth:`among` selects, as the search does.
        complete: label -> ``(Q,)`` bool: the query has ``k`` eligible rows in the block.
    """

    blocks: Tensor
    sq_dist: dict
    index: dict
    search_dist: dict
    complete: dict

    def among(self, queries: Tensor, labels, n_neighbors: int) -> tuple[Tensor, Tensor] | None:
        """The ``n_neighbors`` nearest rows of the blocks ``labels`` for the query indices ``queries``.

        Returns ``(sq_dist, index)``, ``(len(queries), n_neighbors)``, with ``index`` counted
        among the selected rows in database order (the ids a search over just those rows would
        return), or None when a block was not searched or holds fewer than ``n_neighbors``
        eligible rows for a query, or ``n_neighbors`` exceeds the kept lists.
        """
        labels = sorted({int(b) for b in labels})
        if not labels or any(b not in self.index for b in labels):
            return None
        if any(self.index[b].shape[1] < n_neighbors or not bool(self.complete[b][queries].all()) for b in labels):
            return None
        d = torch.cat([self.sq_dist[b][queries] for b in labels], 1)
        i = torch.cat([self.index[b][queries] for b in labels], 1)
        # as the search over those rows: the k smallest search distances, then sorted exactly
        _, pick = torch.topk(torch.cat([self.search_dist[b][queries] for b in labels], 1), n_neighbors, dim=1,
                             largest=False)
        d, order = d.gather(1, pick).sort(dim=1)
        i = i.gather(1, pick).gather(1, order)
        keep = torch.isin(self.blocks, torch.tensor(labels, dtype=self.blocks.dtype, device=self.blocks.device))
        local = torch.cumsum(keep.long(), 0) - 1
        return d, local[i]


def _exact_sorted(queries: Tensor, database: Tensor, ind: Tensor, return_order: bool = False):
    """Exact squared distances of the pairs ``(row, ind)``, in the input dtype, ascending (and,
    with ``return_order``, the permutation of ``ind``'s columns that sorts them)."""
    val = (queries[:, None, :] - _rows(database, ind)).square().sum(-1)
    val, order = val.sort(dim=1)
    if return_order:
        return val, ind.gather(1, order), order
    return val, ind.gather(1, order)


def knn_recall(found: Tensor, exact: Tensor) -> float:
    """Fraction of the exact neighbour ids that ``found`` contains, row by row (both ``(Q, k)``)."""
    if found.shape != exact.shape:
        raise ValueError(f"expected two (Q, k) index tensors of one shape, got {tuple(found.shape)} and {tuple(exact.shape)}")
    hit = (found[:, :, None] == exact[:, None, :]).any(1)
    return float(hit.double().mean().item()) if hit.numel() else 1.0


def _rows(x: Tensor, index: Tensor) -> Tensor:
    """``x[index]`` for an integer tensor of any shape (``index_select`` is the fast gather)."""
    return x.index_select(0, index.reshape(-1)).view(*index.shape, x.shape[1])


#: The one-line error of ``knn=approx`` without faiss (raised by :func:`approximate_knn` and by the
#: config check, so a run stops before any work).
FAISS_MISSING = "embedding.knn=approx needs faiss: pip install 'rgbdpose[fast]' (or pip install faiss-cpu)"


def require_faiss():
    """The ``faiss`` module, or ImportError with :data:`FAISS_MISSING`."""
    # faiss's loader logs every CPU build it tries at INFO ("Could not load library with
    # AVX512 support ... ModuleNotFoundError"), which reads like an error in a run's log.
    logging.getLogger("faiss.loader").setLevel(logging.WARNING)
    try:
        import faiss
    except ImportError as e:
        raise ImportError(FAISS_MISSING) from e
    return faiss


@contextmanager
def _faiss_threads(faiss, n: int):
    """faiss's OpenMP thread count for a block; the caller's setting is restored after."""
    old = faiss.omp_get_max_threads()
    faiss.omp_set_num_threads(max(1, int(n)))
    try:
        yield
    finally:
        faiss.omp_set_num_threads(old)


def _hnsw_search(xc: Tensor, want: int, hnsw_m: int, ef_construction: int, ef_search: int, seed: int,
                 threads: int | None) -> Tensor:
    """Row ids of the ``want`` nearest rows of every row of the float32 CPU ``xc`` by a faiss HNSW
    index (built on one thread, rows inserted in a ``seed`` permutation), -1 where faiss found none."""
    faiss = require_faiss()
    m = xc.shape[0]
    order = torch.randperm(m, generator=torch.Generator().manual_seed(int(seed)))
    index = faiss.IndexHNSWFlat(xc.shape[1], int(hnsw_m))
    index.hnsw.efConstruction = int(ef_construction)
    with _faiss_threads(faiss, 1):  # one thread: a reproducible graph
        index.add(xc[order].numpy())
    index.hnsw.efSearch = max(int(ef_search), want)
    with _faiss_threads(faiss, threads if threads is not None else torch.get_num_threads()):
        _, found = index.search(xc.numpy(), want)
    found = torch.from_numpy(found)
    return torch.where(found >= 0, order[found.clamp(min=0)], -1)  # index positions -> row ids


def _first_eligible(ids: Tensor, g: Tensor, k: int) -> Tensor:
    """Each row's first ``k`` ids (in ``ids``' order) outside its own group ``g``; -1 where fewer."""
    bad = (ids < 0) | (g[ids.clamp(min=0)] == g[:, None])
    # faiss returns each row's neighbours nearest first; the stable sort keeps that order
    # among the eligible ones and moves the ineligible ones to the end.
    pos = torch.argsort(bad.to(torch.int8), dim=1, stable=True)[:, :k]
    return ids.gather(1, pos).masked_fill(bad.gather(1, pos), -1)


def approximate_knn(
    x: Tensor,
    n_neighbors: int,
    groups: Tensor | None = None,
    *,
    hnsw_m: int = 16,
    ef_construction: int = 40,
    ef_search: int = 64,
    seed: int = 0,
    threads: int | None = None,
) -> tuple[Tensor, Tensor]:
    """Approximate k nearest neighbours of every row of ``x`` among the other rows, by faiss HNSW.

    An HNSW graph index (``faiss.IndexHNSWFlat``; Malkov & Yashunin, TPAMI 2020) over all rows
    is searched with every row as a query. Neighbours of the row's own group are excluded by
    asking for ``k + g`` neighbours (``g`` = the size of the largest group: no query has more
    ineligible rows than that, itself included) and keeping the first ``k``
    eligible ones. A row whose answer still has fewer than ``k`` eligible neighbours (the
    search is approximate) is searched exactly (:func:`knn_search`).

    faiss works in float32 on the CPU: a CUDA input is searched on the CPU and the result
    moved back (:func:`rgbdpose.embedding.local_feature_graph` uses the exact torch search
    on CUDA instead). The returned squared distances are recomputed exactly in the input
    dtype, as in :func:`knn_search`.

    Determinism: faiss adds rows to an HNSW graph in an unspecified order when it adds with
    several threads, so the index is built on one thread (the search, which is
    deterministic, uses ``threads``). The insertion order is a permutation drawn from
    ``seed``, so the result depends on the seed and on nothing else.

    Args:
        x: ``(M, F)`` floating points (queries and database at once).
        n_neighbors: ``k``; ``1 <= k <`` the eligible rows of every query.
        groups: optional ``(M,)`` int ids; neighbours of the same group are excluded (the
            point itself always is).
        hnsw_m: links per node of the HNSW graph (faiss's ``M``).
        ef_construction: candidate list size while building.
        ef_search: candidate list size while searching (raised to ``k + g`` when smaller).
        seed: seeds the insertion order.
        threads: faiss threads of the search; None = ``torch.get_num_threads()``.

    Returns:
        ``(sq_dist (M, k), index (M, k))``, ascending, as :func:`knn_search`.

    Raises:
        ImportError: faiss is not installed (:data:`FAISS_MISSING`).
        ValueError: bad shapes or ``k`` out of range.

    Example:
        >>> d2, idx = approximate_knn(torch.randn(1000, 8), 5)
        >>> idx.shape
        torch.Size([1000, 5])
    """
    if not isinstance(x, Tensor) or x.dim() != 2 or not x.dtype.is_floating_point:
        got = f"{x.dtype} {tuple(x.shape)}" if isinstance(x, Tensor) else type(x).__name__
        raise ValueError(f"expected x as a floating (M, F) tensor, got {got}")
    m = x.shape[0]
    if groups is not None and (not isinstance(groups, Tensor) or groups.shape != (m,)):
        raise ValueError(f"expected groups of shape ({m},), got {getattr(groups, 'shape', groups)}")
    k = int(n_neighbors)
    for name, v in (("hnsw_m", hnsw_m), ("ef_construction", ef_construction), ("ef_search", ef_search)):
        if int(v) < 1:
            raise ValueError(f"expected {name} >= 1, got {v}")
    rows = torch.arange(m)
    g = groups.detach().cpu().long() if groups is not None else rows  # own row = its own group
    biggest = int(torch.bincount(g - g.min()).max()) if m else 0
    if not 1 <= k <= m - biggest:
        raise ValueError(f"expected 1 <= n_neighbors <= {m - biggest} (rows outside the largest group), got {n_neighbors}")
    xc = x.detach().to("cpu", torch.float32).contiguous()
    ids = _hnsw_search(xc, min(m, k + biggest), hnsw_m, ef_construction, ef_search, seed, threads)
    nbr = _first_eligible(ids, g, k)
    short = (nbr < 0).any(1)
    if bool(short.any()):
        q = short.nonzero(as_tuple=True)[0]
        _, nbr[q] = knn_search(xc[q], xc, k, g[q], g, search_dtype=None)
    d2 = pair_sq_dist(x, nbr.to(x.device))
    d2, o = d2.sort(dim=1)
    return d2, nbr.to(x.device).gather(1, o)


def pair_sq_dist(x: Tensor, nbr: Tensor, chunk_elements: int = 1 << 22) -> Tensor:
    """Exact ``||x_i - x_nbr[i, j]||^2`` in the input dtype, ``(M, k)``.

    As ``|a|^2 + |b|^2 - 2 a.b`` over row blocks: the gathered ``(rows, k, F)`` neighbour block
    is bounded by ``chunk_elements`` (a whole ``(M, k, F)`` block would be 440 MB in float64
    for the 27 000 GB features of one category).
    """
    sq = x.square().sum(1)
    step = max(1, chunk_elements // max(1, nbr.shape[1] * x.shape[1]))
    out = torch.empty(nbr.shape, dtype=x.dtype, device=x.device)
    for s in range(0, x.shape[0], step):
        r = slice(s, s + step)
        dot = torch.bmm(_rows(x, nbr[r]), x[r, :, None]).squeeze(2)
        out[r] = (sq[r, None] + sq[nbr[r]] - 2.0 * dot).clamp(min=0.0)
    return out

