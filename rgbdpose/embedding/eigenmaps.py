"""Laplacian eigenmaps: the generalized eigenproblem ``L y = lambda D y``.

The affinity ``A`` (symmetric, non-negative) defines the degree ``D = diag(A 1)`` and the
graph Laplacian ``L = D - A``. Laplacian eigenmaps (Belkin & Niyogi, 2003) minimise
``tr(Y^T L Y)`` subject to ``Y^T D Y = I``; the minimisers are the generalized eigenvectors
of ``L y = lambda D y`` with the smallest eigenvalues. With ``v = D^{1/2} y`` this is the
ordinary symmetric problem ``(I - D^{-1/2} A D^{-1/2}) v = lambda v`` (docs/method.md §3),
which is what every solver here works on. The eigenvector of ``lambda = 0`` is constant on a
connected graph (``y = 1 / sqrt(sum D)``) and is dropped.

This is the problem ``sklearn.manifold.spectral_embedding(A, norm_laplacian=True,
drop_first=True)`` solves; the result agrees with it up to column sign (the tests check).

Solvers:

* ``"eigh"``: dense ``torch.linalg.eigh`` in float64 on the input's device. Differentiable.
  Cost O(N^3) time and O(N^2) memory, so only for N up to a few thousand.
* ``"eigsh"``: scipy's ARPACK Lanczos on the sparse normalised adjacency
  ``M = D^{-1/2} A D^{-1/2}``, asking for its *largest* algebraic eigenvalues
  (``1 - lambda``). These converge much faster than the smallest eigenvalues of ``L``
  and need no factorisation (shift-invert would need a sparse LU). CPU, no gradient.
* ``"lobpcg"``: ``torch.lobpcg`` on the same ``M`` (largest eigenvalues), on the input's
  device (use it on CUDA). No gradient. Needs ``N >= 3 (n_components + 1)``.
* ``"auto"``: ``"eigh"`` for ``N <= dense_max_nodes``, else ``"eigsh"`` on CPU and
  ``"lobpcg"`` on CUDA.

``precision="single"`` runs the iterative solvers in float32 (ARPACK's ``ssaupd`` instead of
``dsaupd``; LOBPCG on a float32 matrix). Their cost is memory traffic over the Lanczos basis,
so a solve takes about half the time: 1.6-1.8 s against 2.8 s for the 100 vectors of a
13 500-node default category graph, one thread, with eigenvalues within 4e-6 of double
precision's and every eigenvector's cosine with it above 0.99999 (measured 2026-12-24,
docs/benchmarks.md). The degrees and ``D^{-1/2}`` stay float64; the dense ``"eigh"`` always
runs in float64 (it carries the gradient).

The diagonal of ``A`` is ignored (self-loops cancel in ``L`` but would change ``D``); this
matches ``scipy.sparse.csgraph.laplacian``, which sklearn uses.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from torch import Tensor

from rgbdpose.profiling import stage
__all__ = [
    "DisconnectedGraphWarning",
    "laplacian_eigenmaps",
    "check_affinity",
    "deterministic_sign",
]

_SOLVERS = ("auto", "eigh", "lobpcg", "eigsh")
_PRECISIONS = {"double": torch.float64, "single": torch.float32}


class DisconnectedGraphWarning(UserWarning):
    """The affinity graph has more than one connected component.

    The eigenproblem then has one zero eigenvalue per component; only the first eigenvector
    is dropped, so the embedding holds component indicators and is not a manifold embedding.
    """


def _is_sparse(a: Tensor) -> bool:
    return a.layout in (torch.sparse_coo, torch.sparse_csr)


def _to_coo(a: Tensor) -> Tensor:
    if a.layout == torch.sparse_csr:
        a = a.to_sparse_coo()
    return a.coalesce()


def _sparse_asymmetry(a: Tensor) -> Tensor:
    """``max |A - A^T|`` of a coalesced COO ``a``. Where the pattern is symmetric (the graphs here
    are, by construction) the transpose's entries are ``a``'s own in another order, found by one
    sort of the transposed keys: the same maximum as coalescing ``A - A^T``, about 7x as fast.
    Otherwise ``A - A^T`` is coalesced."""
    n = a.shape[1]
    idx, vals = a.indices(), a.values()
    if not vals.numel():
        return vals.new_tensor(0.0)
    key_t = idx[1] * n + idx[0]
    perm = torch.argsort(key_t)
    if torch.equal(key_t[perm], idx[0] * n + idx[1]):  # coalesced: ``idx`` is sorted by row * n + col
        return (vals[perm] - vals).abs().max()
    diff = (a - a.t()).coalesce().values()
    return diff.abs().max() if diff.numel() else vals.new_tensor(0.0)


def check_affinity(affinity: Tensor, symmetry_tol: float = 1e-6) -> Tensor:
    """Validate an affinity matrix and return it as a dense tensor or a coalesced COO tensor.

    Args:
        affinity: ``(N, N)`` dense tensor or torch sparse (COO or CSR) tensor.
        symmetry_tol: allowed ``max |A - A^T|`` relative to ``max |A|``.

    Returns:
        The same matrix (dense stays dense; sparse becomes coalesced COO). Never mutated.

    Raises:
        TypeError: not a floating tensor.
        ValueError: not square, not finite, negative entries, or not symmetric.
    """
    if isinstance(affinity, np.ndarray):
        affinity = torch.from_numpy(affinity)
    if not isinstance(affinity, Tensor):
        raise TypeError(f"expected affinity as a torch.Tensor (dense, sparse COO or CSR), got {type(affinity).__name__}")
    if affinity.dim() != 2 or affinity.shape[0] != affinity.shape[1]:
        raise ValueError(f"expected a square affinity of shape (N, N), got {tuple(affinity.shape)}")
    if not affinity.dtype.is_floating_point:
        raise TypeError(f"expected a floating-point affinity, got dtype {affinity.dtype}")
    if _is_sparse(affinity):
        a = _to_coo(affinity)
        vals = a.values()
        if not torch.isfinite(vals).all():
            raise ValueError("expected a finite affinity, got NaN or Inf entries")
        if (vals < 0).any():
            raise ValueError(f"expected non-negative affinity weights, got a minimum of {vals.min().item():.3g}")
        scale = vals.abs().max() if vals.numel() else vals.new_tensor(0.0)
        asym = _sparse_asymmetry(a)
    else:
        a = affinity
        if not torch.isfinite(a).all():
            raise ValueError("expected a finite affinity, got NaN or Inf entries")
        if (a < 0).any():
            raise ValueError(f"expected non-negative affinity weights, got a minimum of {a.min().item():.3g}")
        scale = a.abs().max() if a.numel() else a.new_tensor(0.0)
        asym = (a - a.T).abs().max() if a.numel() else a.new_tensor(0.0)
    if asym.item() > symmetry_tol * max(scale.item(), 1e-300):
        raise ValueError(
            f"expected a symmetric affinity (max |A - A^T| <= {symmetry_tol:g} * max |A|), "
            f"got max |A - A^T| = {asym.item():.3g} with max |A| = {scale.item():.3g}"
        )
    return a


def deterministic_sign(y: Tensor) -> Tensor:
    """Flip each column so that its largest-magnitude entry is positive.

    The same convention as sklearn's ``_deterministic_vector_sign_flip`` (first maximum wins).

    Args:
        y: ``(N, d)``.

    Returns:
        ``(N, d)``, a new tensor.
    """
    idx = y.abs().argmax(dim=0, keepdim=True)
    s = torch.sign(torch.gather(y, 0, idx))
    s = torch.where(s == 0, torch.ones_like(s), s)
    return y * s


def _n_components_connected(a: Tensor) -> int:
    """Number of connected components (scipy on the CPU copy of the sparsity pattern)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = a.shape[0]
    if _is_sparse(a):
        idx = a.indices().cpu().numpy()
        mask = (a.values() > 0).cpu().numpy()
        rows, cols = idx[0][mask], idx[1][mask]
    else:
        nz = (a.detach() > 0).nonzero().cpu().numpy()
        rows, cols = nz[:, 0], nz[:, 1]
    g = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n)).tocsr()
    ncomp, _ = connected_components(g, directed=False)
    return int(ncomp)


def _choose_solver(solver: str, n: int, k: int, device: torch.device, dense_max_nodes: int, n_components: int) -> str:
    """``"auto"`` resolved by size and device, and the iterative solvers' size limits checked."""
    if solver == "auto":
        if n <= dense_max_nodes:
            solver = "eigh"
        elif device.type == "cuda":
            solver = "lobpcg" if n >= 3 * k else "eigh"
        else:
            solver = "eigsh" if k < n - 1 else "eigh"
    if solver == "eigsh" and k >= n - 1:
        raise ValueError(f"solver='eigsh' needs n_components + 1 < N - 1, got n_components = {n_components}, N = {n}")
    if solver == "lobpcg" and n < 3 * k:
        raise ValueError(f"solver='lobpcg' needs N >= 3 (n_components + 1), got n_components = {n_components}, N = {n}")
    return solver


def _degree(a: Tensor):
    """The off-diagonal entries and the float64 degree of every node (self-loops removed, the
    scipy.sparse.csgraph.laplacian convention). Returns ``(idx, vals, a64, deg)``: the sparse
    entries for a sparse ``a`` (else None), the dense float64 matrix for a dense ``a`` (else None)."""
    n, device = a.shape[0], a.device
    idx = vals = a64 = None
    if _is_sparse(a):
        idx = a.indices()
        off = idx[0] != idx[1]
        idx = idx[:, off]
        vals = a.values()[off].to(torch.float64)
        deg = torch.zeros(n, dtype=torch.float64, device=device).index_add_(0, idx[0], vals)
    else:
        a64 = a.to(torch.float64)
        a64 = a64 - torch.diag_embed(torch.diagonal(a64))
        deg = a64.sum(dim=1)
    n_isolated = int((deg <= 0).sum().item())
    if n_isolated:
        raise ValueError(
            f"expected every node to have a positive degree, got {n_isolated} isolated node(s) "
            f"(e.g. node {int((deg <= 0).nonzero()[0].item())}); remove them or connect them"
        )
    return idx, vals, a64, deg


def _solve_eigh(a: Tensor, idx, vals, a64, dinv: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The k smallest eigenpairs of the dense ``I - D^{-1/2} A D^{-1/2}``."""
    n, device = a.shape[0], a.device
    if _is_sparse(a):
        m = torch.zeros(n, n, dtype=torch.float64, device=device)
        m[idx[0], idx[1]] = vals * dinv[idx[0]] * dinv[idx[1]]
    else:
        m = dinv[:, None] * a64 * dinv[None, :]
    lsym = torch.eye(n, dtype=torch.float64, device=device) - m
    lsym = 0.5 * (lsym + lsym.T)  # exact symmetry for eigh's backward
    evals, evecs = torch.linalg.eigh(lsym)
    return evals[:k], evecs[:, :k]


def _solve_eigsh(idx: Tensor, w: Tensor, n: int, k: int, tol: float, seed: int, max_iter, device,
                 dtype: torch.dtype = torch.float64) -> tuple[Tensor, Tensor]:
    """ARPACK on the sparse ``M = D^{-1/2} A D^{-1/2}`` (entries ``w`` at ``idx``): its k largest
    eigenpairs are the k smallest of ``I - M``. ``dtype`` float32 runs ARPACK in single precision;
    the eigenpairs come back in float64 either way."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import eigsh

    ij = idx.cpu().numpy()
    npdt = np.float32 if dtype == torch.float32 else np.float64
    mat = coo_matrix((w.cpu().numpy().astype(npdt), (ij[0], ij[1])), shape=(n, n)).tocsr()
    rng = np.random.default_rng(seed)
    v0 = rng.uniform(-1.0, 1.0, n).astype(npdt)
    # Lanczos subspace: a bit more than 2k speeds convergence of clustered eigenvalues.
    ncv = min(n, max(2 * k + 1, k + 64))
    mu, vec = eigsh(mat, k=k, which="LA", tol=tol, v0=v0, ncv=ncv, maxiter=max_iter)
    mu, vec = mu.astype(np.float64), vec.astype(np.float64)
    order = np.argsort(-mu)
    return torch.from_numpy(1.0 - mu[order]).to(device), torch.from_numpy(np.ascontiguousarray(vec[:, order])).to(device)


def _solve_lobpcg(idx: Tensor, w: Tensor, deg: Tensor, n: int, k: int, tol: float, seed: int, max_iter,
                  device, dtype: torch.dtype = torch.float64) -> tuple[Tensor, Tensor]:
    """torch.lobpcg on the same sparse ``M`` (it runs on CUDA), in ``dtype``; float64 eigenpairs back."""
    mat = torch.sparse_coo_tensor(idx, w.to(dtype), (n, n), dtype=dtype, device=device, check_invariants=False).coalesce()
    gen = torch.Generator(device="cpu").manual_seed(seed)
    x0 = torch.randn(n, k, generator=gen, dtype=torch.float64).to(device)
    # The trivial eigenvector of M is known exactly: start from it for faster convergence.
    x0[:, 0] = deg.sqrt()
    with torch.no_grad():
        mu, vec = torch.lobpcg(mat, k=k, X=x0.to(dtype), largest=True, tol=tol, niter=max_iter if max_iter else 1000)
    mu, vec = mu.to(torch.float64), vec.to(torch.float64)
    order = torch.argsort(-mu)
    return 1.0 - mu[order], vec[:, order]


def _check_n_components(n_components, n: int) -> None:
    """``n_components`` is an int with ``1 <= n_components < N``."""
    if isinstance(n_components, bool) or not isinstance(n_components, (int, np.integer)):
        raise TypeError(f"expected n_components as an int, got {type(n_components).__name__}")
    if not 1 <= n_components < n:
        raise ValueError(
            f"expected 1 <= n_components < number of nodes N = {n} (the trivial eigenvector is dropped), "
            f"got n_components = {n_components}"
        )


def _warn_if_disconnected(a: Tensor) -> None:
    """:class:`DisconnectedGraphWarning` (at :func:`laplacian_eigenmaps`' caller) for more than one component."""
    ncomp = _n_components_connected(a)
    if ncomp > 1:
        warnings.warn(
            f"the affinity graph has {ncomp} connected components; the embedding will separate "
            "components instead of following the manifold (raise n_neighbors or the bandwidths)",
            DisconnectedGraphWarning,
            stacklevel=3,
        )


def _solve(solver: str, a: Tensor, idx, vals, a64, deg: Tensor, dinv: Tensor, k: int, tol: float, seed: int,
           max_iter, dtype: torch.dtype = torch.float64) -> tuple[Tensor, Tensor]:
    """The k smallest eigenpairs of ``I - D^{-1/2} A D^{-1/2}`` by the resolved ``solver``."""
    n = a.shape[0]
    if solver == "eigh":
        return _solve_eigh(a, idx, vals, a64, dinv, k)
    if not _is_sparse(a):
        idx = (a64 != 0).nonzero().T
        vals = a64[idx[0], idx[1]]
    w = (vals * dinv[idx[0]] * dinv[idx[1]]).detach()
    if solver == "eigsh":
        return _solve_eigsh(idx, w, n, k, tol, seed, max_iter, a.device, dtype)
    return _solve_lobpcg(idx, w, deg, n, k, tol, seed, max_iter, a.device, dtype)


@stage("eigensolver")
def laplacian_eigenmaps(
    affinity: Tensor,
    n_components: int,
    solver: str = "auto",
    dense_max_nodes: int = 2000,
    tol: float = 1e-6,
    seed: int = 0,
    *,
    symmetry_tol: float = 1e-6,
    return_eigenvalues: bool = False,
    max_iter: int | None = None,
    check_connected: bool = True,
    drop_first: bool = True,
    precision: str = "double",
):
    """Laplacian eigenmap of a graph: the generalized eigenvectors of ``L y = lambda D y``.

    Args:
        affinity: ``(N, N)`` symmetric non-negative affinity, dense or torch sparse (COO/CSR).
            The diagonal is ignored. Never mutated.
        n_components: ``d``, the number of non-trivial eigenvectors kept; ``1 <= d < N``.
        solver: ``"auto"``, ``"eigh"``, ``"eigsh"`` or ``"lobpcg"`` (see the module docstring).
        dense_max_nodes: ``"auto"`` uses dense ``eigh`` up to this many nodes. 2000 nodes take a
            few seconds in float64 on 2 CPU cores; above, ARPACK is faster (it needs only d + 1 vectors).
        tol: relative convergence tolerance of the iterative solvers (ARPACK ``tol``,
            LOBPCG ``tol``); unused by ``"eigh"``. The default 1e-6 gives the eigenvalues of a
            13.5k-node category graph to ~1e-10 (checked against 1e-8), in a fraction of the
            time: ARPACK's cost on the clustered spectrum of a manifold graph grows fast with
            tighter tolerances.
        seed: seeds the iterative solvers' start vectors, so runs repeat exactly.
        symmetry_tol: allowed asymmetry, ``max |A - A^T| <= symmetry_tol * max |A|``.
        return_eigenvalues: also return the ``d`` kept eigenvalues ``lambda`` (ascending).
        max_iter: iteration cap of the iterative solvers (default: the solver's own).
        check_connected: count connected components and warn when there is more than one.
        drop_first: drop the trivial eigenvector (default). With False, ``d + 1`` columns come
            back, the first constant on a connected graph.
        precision: ``"double"`` (default) or ``"single"``: the working precision of the iterative
            solvers (see the module docstring); ``"eigh"`` ignores it.

    Returns:
        ``Y`` of shape ``(N, d)`` with ``Y^T D Y = I``, columns ordered by ascending
        eigenvalue, each with its largest-magnitude entry positive; dtype of ``affinity``,
        on its device. With ``return_eigenvalues``, the tuple ``(Y, lambdas (d,))``.

    Raises:
        ValueError: bad affinity (see :func:`check_affinity`), ``n_components`` out of range,
            an unknown solver, or a node with zero degree.

    Warns:
        DisconnectedGraphWarning: the graph has more than one connected component.

    Example:
        >>> a = torch.rand(50, 50, dtype=torch.float64); a = a + a.T
        >>> laplacian_eigenmaps(a, 3, solver="eigh").shape
        torch.Size([50, 3])
    """
    if solver not in _SOLVERS:
        raise ValueError(f"expected solver in {_SOLVERS}, got {solver!r}")
    if precision not in _PRECISIONS:
        raise ValueError(f"expected precision in {tuple(_PRECISIONS)}, got {precision!r}")
    a = check_affinity(affinity, symmetry_tol=symmetry_tol)
    n = a.shape[0]
    _check_n_components(n_components, n)
    k = int(n_components) + 1
    out_dtype = a.dtype
    solver = _choose_solver(solver, n, k, a.device, dense_max_nodes, n_components)
    idx, vals, a64, deg = _degree(a)
    if check_connected:
        _warn_if_disconnected(a)
    dinv = deg.rsqrt()
    evals, v = _solve(solver, a, idx, vals, a64, deg, dinv, k, tol, seed, max_iter, _PRECISIONS[precision])

    y = dinv[:, None] * v  # y = D^{-1/2} v, so Y^T D Y = V^T V = I
    y = deterministic_sign(y)
    first = 1 if drop_first else 0
    y = y[:, first:].to(out_dtype)
    evals = evals[first:].to(out_dtype)
    if return_eigenvalues:
        return y, evals
    return y
