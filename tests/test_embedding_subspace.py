"""Tests of rgbdpose.embedding.subspace: forward against torch.linalg.eigh, the backward against
gradcheck and central finite differences of projector-invariant losses, a repeated kept
eigenvalue (where eigh's own backward fails) and a dHOG-like eigenmap pipeline."""

import pytest
import torch

from rgbdpose.embedding import laplacian_eigenmaps, subspace_eigh

DT = torch.float64


def sym_matrix(n, seed, spread=1.0):
    g = torch.Generator().manual_seed(seed)
    b = torch.randn(n, n, generator=g, dtype=DT)
    return spread * 0.5 * (b + b.T)


def spectrum_matrix(lam, q):
    a = q @ torch.diag(lam) @ q.T
    return 0.5 * (a + a.T)


def projector_loss(w, c, k, largest=False, skip=0):
    """``L(A) = sum(W o U_k U_k^T) + sum(c o lambda_k)``: sees U_k only through the projector."""
    def loss(a):
        lam, u = subspace_eigh(a, k, largest=largest, skip=skip)
        return (w * (u @ u.T)).sum() + (c * lam).sum()
    return loss


def central_difference(f, a, e, eps=1e-6):
    return (f(a + eps * e) - f(a - eps * e)) / (2 * eps)


@pytest.mark.parametrize("largest", [False, True])
@pytest.mark.parametrize("skip", [0, 1])
def test_forward_equals_eigh(largest, skip):
    a = sym_matrix(7, seed=1)
    lam, u = subspace_eigh(a, 3, largest=largest, skip=skip)
    ev, vec = torch.linalg.eigh(a)
    idx = [6 - skip - i for i in range(3)] if largest else [skip + i for i in range(3)]
    assert lam.shape == (3,) and u.shape == (7, 3)
    torch.testing.assert_close(lam, ev[idx])
    torch.testing.assert_close(u, vec[:, idx])
    torch.testing.assert_close(u.T @ u, torch.eye(3, dtype=DT))


def test_bad_input_raises():
    a = sym_matrix(5, seed=0)
    with pytest.raises(ValueError, match="square"):
        subspace_eigh(a[:, :4], 2)
    with pytest.raises(TypeError, match="floating"):
        subspace_eigh(torch.ones(4, 4, dtype=torch.long), 2)
    with pytest.raises(ValueError, match="skip \\+ k <= n"):
        subspace_eigh(a, 5, skip=1)
    with pytest.raises(ValueError, match="k >= 1"):
        subspace_eigh(a, 0)
    with pytest.raises(TypeError, match="k as an int"):
        subspace_eigh(a, 2.0)


@pytest.mark.parametrize("largest,skip", [(False, 0), (True, 0), (False, 1)])
def test_gradcheck_projector_invariant(largest, skip):
    g = torch.Generator().manual_seed(3)
    n, k = 7, 3
    w, c = torch.randn(n, n, generator=g, dtype=DT), torch.randn(k, generator=g, dtype=DT)
    loss = projector_loss(w, c, k, largest=largest, skip=skip)
    b = sym_matrix(n, seed=4).requires_grad_(True)
    ev = torch.linalg.eigvalsh(b.detach())
    assert (ev.diff() > 0.05).all()  # a well-separated spectrum
    # Symmetrise inside: eigh reads one triangle, so only symmetric perturbations are meaningful.
    assert torch.autograd.gradcheck(lambda x: loss(0.5 * (x + x.T)), (b,), eps=1e-6, atol=1e-6)


def test_generic_spectrum_matches_eigh_backward():
    """Away from degeneracies a projector-invariant loss has the same gradient as through eigh."""
    g = torch.Generator().manual_seed(5)
    n, k = 8, 3
    w, c = torch.randn(n, n, generator=g, dtype=DT), torch.randn(k, generator=g, dtype=DT)
    a0 = sym_matrix(n, seed=6)
    a = a0.clone().requires_grad_(True)
    projector_loss(w, c, k)(a).backward()
    b = a0.clone().requires_grad_(True)
    ev, vec = torch.linalg.eigh(b)
    ((w * (vec[:, :k] @ vec[:, :k].T)).sum() + (c * ev[:k]).sum()).backward()
    torch.testing.assert_close(a.grad, 0.5 * (b.grad + b.grad.T))


def _repeated_case(q_kind):
    """``A = Q diag(lambda) Q^T``, lambda_1 = lambda_2 = 1 kept, 3..8 discarded (gap 2)."""
    n = 8
    lam = torch.tensor([1.0, 1.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], dtype=DT)
    g = torch.Generator().manual_seed(7)
    if q_kind == "random":
        q = torch.linalg.qr(torch.randn(n, n, generator=g, dtype=DT))[0]
    else:
        # Q mixes only the discarded eigenvectors: the kept pair stays exactly degenerate in
        # floating point, so eigh returns two equal eigenvalues.
        q = torch.eye(n, dtype=DT)
        q[2:, 2:] = torch.linalg.qr(torch.randn(n - 2, n - 2, generator=g, dtype=DT))[0]
    return spectrum_matrix(lam, q), torch.randn(n, n, generator=g, dtype=DT), g


@pytest.mark.parametrize("q_kind", ["random", "kept_block_exact"])
def test_repeated_kept_eigenvalue(q_kind):
    a0, w, g = _repeated_case(q_kind)
    n = a0.shape[0]
    # Equal weights on the degenerate pair: lambda_1 and lambda_2 alone are not differentiable
    # there (they split as the min and max of a 2x2 problem), their sum is.
    c = torch.full((2,), 0.7, dtype=DT)
    loss = projector_loss(w, c, 2)
    a = a0.clone().requires_grad_(True)
    loss(a).backward()
    assert torch.isfinite(a.grad).all()
    for _ in range(3):
        e = torch.randn(n, n, generator=g, dtype=DT)
        e = e + e.T
        fd = central_difference(loss, a0, e)
        torch.testing.assert_close((a.grad * e).sum(), fd, rtol=1e-6, atol=1e-7)


def test_eigh_backward_fails_at_repeated_kept_eigenvalue():
    """Why subspace_eigh exists: eigh's backward divides by lambda_1 - lambda_2 = 0."""
    a0, w, _ = _repeated_case("kept_block_exact")
    ev = torch.linalg.eigvalsh(a0)
    assert ev[0] == ev[1]
    a = a0.clone().requires_grad_(True)
    ev, vec = torch.linalg.eigh(a)
    u = vec[:, :2]
    ((w * (u @ u.T)).sum() + 0.7 * ev[:2].sum()).backward()
    assert not torch.isfinite(a.grad).all()


def _dhog_like_kernel(x, sigma, d, s_g, cmat, use_subspace=True):
    """RBF affinity of descriptors -> normalised Laplacian (as eigenmaps.py builds it) -> the d
    non-trivial eigenvectors, ``Y = D^{-1/2} V`` -> RBF kernel G on the embedded points."""
    d2 = (x[:, None, :] - x[None, :, :]).square().sum(-1)
    w = torch.exp(-d2 / (2.0 * sigma**2)) * (1.0 - torch.eye(x.shape[0], dtype=x.dtype))
    dinv = w.sum(1).rsqrt()
    lsym = torch.eye(x.shape[0], dtype=x.dtype) - dinv[:, None] * w * dinv[None, :]
    lsym = 0.5 * (lsym + lsym.T)
    if use_subspace:
        _, v = subspace_eigh(lsym, d, skip=1)  # skip the trivial eigenvector, as drop_first does
    else:
        v = torch.linalg.eigh(lsym)[1][:, 1 : d + 1]
    y = dinv[:, None] * v
    dy2 = (y[:, None, :] - y[None, :, :]).square().sum(-1)  # smooth at 0, unlike cdist
    g = torch.exp(-dy2 / (2.0 * s_g**2))
    return (cmat * g).sum(), y


def test_dhog_like_pipeline_gradient_wrt_sigma():
    g = torch.Generator().manual_seed(11)
    n, dim, d = 12, 4, 3
    x = torch.randn(n, dim, generator=g, dtype=DT)
    cmat = torch.randn(n, n, generator=g, dtype=DT)
    sigma0, s_g = 1.3, 0.05
    sigma = torch.tensor(sigma0, dtype=DT, requires_grad=True)
    loss, y = _dhog_like_kernel(x, sigma, d, s_g, cmat)
    # The forward is the eigenmap of laplacian_eigenmaps (up to column sign).
    d2 = torch.cdist(x, x).square()
    ref = laplacian_eigenmaps(torch.exp(-d2 / (2.0 * sigma0**2)), d, solver="eigh")
    torch.testing.assert_close(y.abs(), ref.abs())
    loss.backward()
    eps = 1e-5
    fd = (_dhog_like_kernel(x, torch.tensor(sigma0 + eps, dtype=DT), d, s_g, cmat)[0]
          - _dhog_like_kernel(x, torch.tensor(sigma0 - eps, dtype=DT), d, s_g, cmat)[0]) / (2 * eps)
    assert abs(fd.item()) > 1e-3  # a non-trivial gradient
    torch.testing.assert_close(sigma.grad, fd, rtol=1e-5, atol=1e-8)
    # The spectrum here is generic, so eigh's own backward agrees.
    sig2 = torch.tensor(sigma0, dtype=DT, requires_grad=True)
    _dhog_like_kernel(x, sig2, d, s_g, cmat, use_subspace=False)[0].backward()
    torch.testing.assert_close(sigma.grad, sig2.grad)
    assert torch.autograd.gradcheck(lambda s: _dhog_like_kernel(x, s, d, s_g, cmat)[0],
                                    (torch.tensor(sigma0, dtype=DT, requires_grad=True),), eps=1e-6, atol=1e-6)
