"""A symmetric eigensolver whose backward sees only the kept invariant subspace.

A Laplacian eigenmap keeps ``k`` eigenvectors ``U_k`` of a symmetric matrix and drops the
rest. What comes after it here (an RBF kernel on the embedded points, the depth kernel G)
depends on ``U_k`` only through distances between rows of ``Y = D^{-1/2} U_k``, that is
through the Gram matrix ``Y Y^T = D^{-1/2} U_k U_k^T D^{-1/2}``: through the projector
``P = U_k U_k^T`` onto the kept subspace. The embedding is not scaled by the eigenvalues
(``Y^T D Y = I``, see :mod:`rgbdpose.embedding.eigenmaps`), so they enter a loss only if the
caller uses them.

``torch.linalg.eigh``'s backward differentiates every eigenvector separately; it divides by
``lambda_i - lambda_j`` for every pair and returns inf or NaN as soon as two eigenvalues
coincide, even two kept ones, although ``P`` is smooth there: a degenerate pair inside the kept
block only makes the basis of the subspace arbitrary, not the subspace itself.

First-order perturbation of an invariant subspace (Stewart & Sun, "Matrix Perturbation
Theory", 1990, ch. V; the same expansion underlies the Davis-Kahan sin-theta theorem, Davis &
Kahan, SIAM J. Numer. Anal. 7, 1970). Write the full decomposition ``A = U diag(lambda) U^T``,
``U = [U_k, U_d]`` with the kept columns ``U_k`` (n, k) and the discarded ones ``U_d``
(n, n - k). For a symmetric perturbation ``dA``:

    d lambda_l = u_l^T dA u_l                                     (l kept),
    dU_k = U_d [ (U_d^T dA U_k)_{jl} / (lambda_l - lambda_j) ] + U_k Omega,

with ``Omega`` (k, k) skew-symmetric and, where kept eigenvalues coincide, undetermined. The
term ``U_k Omega`` rotates the basis inside the subspace and leaves ``P`` unchanged, so a loss
that sees ``U_k`` only through ``P`` does not see it; it is dropped. Only kept-discarded pairs
``(l, j)`` then appear, and they are separated by the gap between the two parts of the spectrum.

The backward is the adjoint of this map. With the incoming gradients ``Ubar`` (n, k) and
``lbar`` (k,), ``<Ubar, dU_k> + <lbar, d lambda> = <Abar, dA>`` for every symmetric ``dA`` gives

    Abar = sym( U_d (F o (U_d^T Ubar)) U_k^T ) + U_k diag(lbar) U_k^T,
    F_{jl} = 1 / (lambda_l - lambda_j),  sym(X) = (X + X^T) / 2,

``o`` the elementwise product. The symmetrisation makes ``Abar`` the gradient with respect to a
symmetric matrix, so it is the same whichever triangle the solver read.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

__all__ = ["subspace_eigh"]


class _SubspaceEigh(torch.autograd.Function):
    """Eigenpairs ``kept`` of a symmetric matrix; backward from the kept-discarded pairs only."""

    @staticmethod
    def forward(ctx, a: Tensor, kept: Tensor) -> tuple[Tensor, Tensor]:
        evals, evecs = torch.linalg.eigh(a)
        disc = torch.ones(a.shape[0], dtype=torch.bool, device=a.device)
        disc[kept] = False
        ctx.save_for_backward(evals, evecs, kept, disc)
        return evals[kept], evecs[:, kept]

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_evals: Tensor | None, grad_evecs: Tensor | None):
        evals, evecs, kept, disc = ctx.saved_tensors
        uk = evecs[:, kept]
        x = torch.zeros_like(evecs)
        if grad_evecs is not None:
            ud = evecs[:, disc]
            # F_{jl} = 1 / (lambda_l - lambda_j), j discarded, l kept (module docstring).
            f = 1.0 / (evals[kept][None, :] - evals[disc][:, None])
            x = ud @ (f * (ud.T @ grad_evecs)) @ uk.T
        if grad_evals is not None:
            # d lambda_l = u_l^T dA u_l (Stewart & Sun ch. IV, first-order eigenvalue perturbation).
            x = x + (uk * grad_evals[None, :]) @ uk.T
        return 0.5 * (x + x.T), None


def subspace_eigh(a: Tensor, k: int, largest: bool = False, *, skip: int = 0) -> tuple[Tensor, Tensor]:
    """``k`` eigenpairs of a symmetric matrix, differentiable through their invariant subspace.

    The forward is ``torch.linalg.eigh``. The backward is exact for any loss that depends on
    the eigenvectors ``U_k`` only through the projector ``U_k U_k^T`` (distances or inner
    products of the rows of ``U_k``, or of ``D^{-1/2} U_k`` as in a Laplacian eigenmap) and on
    the eigenvalues in any way:

        Abar = sym( U_d (F o (U_d^T Ubar)) U_k^T ) + U_k diag(lbar) U_k^T,
        F_{jl} = 1 / (lambda_l - lambda_j)  (j discarded, l kept),

    (derivation in the module docstring; Stewart & Sun 1990, ch. V). It divides only by the
    gaps between a kept and a discarded eigenvalue, so kept eigenvalues may coincide (where
    ``torch.linalg.eigh``'s backward gives inf or NaN). For a loss that also depends on the
    basis inside the subspace (one column, a sign, a rotation), it returns the gradient of
    the part of the loss that does not: the terms between two kept eigenvectors are dropped.
    The kept and the discarded eigenvalues must not meet (then the subspace itself is not
    differentiable, and the gradient is inf).

    Args:
        a: ``(n, n)`` symmetric floating matrix. Like ``torch.linalg.eigh``, only its lower
            triangle is read; the gradient is symmetric. Never mutated.
        k: number of eigenpairs kept, ``1 <= k`` and ``skip + k <= n``.
        largest: keep the largest eigenvalues (in descending order) instead of the smallest
            (ascending).
        skip: leave out the first ``skip`` eigenpairs of that order and keep the next ``k``. A
            Laplacian eigenmap drops the trivial eigenvector (``skip=1``); the skipped pairs
            count as discarded, so their gap to the kept ones enters the gradient.

    Returns:
        ``(eigenvalues (k,), eigenvectors (n, k))``, the columns orthonormal, in ``a``'s dtype
        and on its device. Column signs are those of ``torch.linalg.eigh``; apply
        :func:`rgbdpose.embedding.deterministic_sign` afterwards for a fixed sign.

    Raises:
        TypeError: ``a`` not a floating tensor, ``k`` or ``skip`` not ints.
        ValueError: ``a`` not square, or ``k``, ``skip`` out of range.

    Example:
        >>> b = torch.randn(6, 6, dtype=torch.float64); a = (b + b.T).requires_grad_()
        >>> lam, u = subspace_eigh(a, 2)
        >>> ((u @ u.T).diagonal().sum() + lam.sum()).backward(); a.grad.shape
        torch.Size([6, 6])
    """
    if not isinstance(a, Tensor) or not a.dtype.is_floating_point:
        got = a.dtype if isinstance(a, Tensor) else type(a).__name__
        raise TypeError(f"expected a as a floating torch.Tensor, got {got}")
    if a.dim() != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"expected a square matrix of shape (n, n), got {tuple(a.shape)}")
    for name, val in (("k", k), ("skip", skip)):
        if isinstance(val, bool) or not isinstance(val, int):
            raise TypeError(f"expected {name} as an int, got {type(val).__name__}")
    n = a.shape[0]
    if k < 1 or skip < 0 or skip + k > n:
        raise ValueError(f"expected k >= 1, skip >= 0 and skip + k <= n = {n}, got k = {k}, skip = {skip}")
    # eigh orders ascending: the largest k after skip are indices n-1-skip down to n-skip-k.
    idx = torch.arange(n - 1 - skip, n - 1 - skip - k, -1) if largest else torch.arange(skip, skip + k)
    return _SubspaceEigh.apply(a, idx.to(a.device))
