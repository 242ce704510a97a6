"""A permutation test of whether a kernel carries the yaw at all, and the F-measure weights gated by it.

``mkl-gated`` (issue 35): the F-measure weights (Qiu & Lane 2009) over the kernels that pass the
test, weight exactly 0 for those that do not. The question the test asks of a training kernel
``K`` is the one the F-measure cannot: is its alignment with the yaw targets more than a kernel
with no yaw in it would show? A kernel that ignores the yaw still has a positive uncentred
alignment with ``VVᵀ`` (the F-measure gives a depth kernel of a yaw-symmetric object 0.4 of the
weight, docs/regression.md), and a centred alignment that is positive by chance.

Statistic: the centred alignment (Cortes, Mohri & Rostamizadeh, JMLR 2012, eq. 1–2)
``A(Kᶜ, Tᶜ) = ⟨HKH, HTH⟩_F / (‖HKH‖_F ‖HTH‖_F)`` with the target kernel of the ``h``-th circular
harmonic, ``T_h[i, j] = cos(h (θ_i − θ_j))``, for ``h = 1`` (the yaw) and ``h = 2`` (the yaw
modulo 180°, what the depth of a shape with a two-fold symmetry still carries).

Null: the training labels are exchangeable when the kernel holds no yaw (every training video
covers the whole turn, so an image's video tells nothing of its yaw). ``B`` seeded permutations
``π`` of the labels give ``A(Kᶜ, (T_h)ᶜ[π, π])``; since centring commutes with a permutation and
the norm does not change, only the inner product is recomputed. The p-value is
``(1 + #{null ≥ observed}) / (B + 1)`` (Phipson & Smyth 2010, "Permutation p-values should never be
zero"). A kernel passes when the smaller of its two p-values is at most ``level / 2`` (Bonferroni
over the two harmonics).

Kernels are the in-sample training kernels. The depth kernel's eigenmap uses no training pose
(``embedding.dhog_pose_prior=false``, the default), so its in-sample rows hold no label the test
rows lack; the visual eigenmap's pose prior does use the poses, which only makes the visual kernel
pass more surely.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from rgbdpose.regression.weighting.alignment import center_kernel

__all__ = ["harmonic_targets", "permutation_alignment_test", "gated_weights"]


def harmonic_targets(V: Tensor, harmonic: int) -> Tensor:
    """``(n, 2)`` targets ``(cos hθ, sin hθ)`` from unit-circle targets ``V = (cos θ, sin θ)``."""
    z = torch.complex(V[:, 0], V[:, 1]) ** harmonic
    return torch.stack([z.real, z.imag], 1)


def permutation_alignment_test(K: Tensor, V: Tensor, n_perm: int = 200, seed: int = 0,
                               harmonics: Sequence[int] = (1, 2)) -> tuple[Tensor, Tensor]:
    """Centred alignment of ``K`` with each harmonic's target kernel, and its permutation p-value.

    Args:
        K: ``(n, n)`` training kernel.
        V: ``(n, 2)`` unit-circle targets of the training poses.
        n_perm: permutations ``B`` of the labels.
        seed: seeds the permutations (the same ones for every harmonic and kernel).
        harmonics: the circular harmonics tested.

    Returns:
        ``(alignments, p_values)``, each ``(len(harmonics),)`` float64.

    Example:
        >>> th = torch.linspace(0, 6.2, 40, dtype=torch.float64)
        >>> V = torch.stack([th.cos(), th.sin()], 1)
        >>> a, p = permutation_alignment_test(V @ V.T, V, n_perm=99)
        >>> round(float(a[0]), 3), float(p[0])
        (1.0, 0.01)
    """
    if K.ndim != 2 or K.shape[0] != K.shape[1] or K.shape[0] != V.shape[0]:
        raise ValueError(f"K must be (n, n) and V (n, 2) with the same n, got {tuple(K.shape)} and {tuple(V.shape)}")
    if not (isinstance(n_perm, int) and n_perm >= 1):
        raise ValueError(f"n_perm must be a positive int, got {n_perm!r}")
    K, V = K.double(), V.double()
    n = K.shape[0]
    Kc = center_kernel(K)
    gen = torch.Generator().manual_seed(int(seed))
    perms = torch.stack([torch.randperm(n, generator=gen) for _ in range(n_perm)]).to(K.device)
    align, pvals = [], []
    for h in harmonics:
        W = harmonic_targets(V, h)
        Tc = center_kernel(W @ W.T)
        scale = torch.linalg.norm(Kc) * torch.linalg.norm(Tc)
        obs = (Kc * Tc).sum() / scale
        # A(Kᶜ, Tᶜ[π, π]) = ⟨Kᶜ[π⁻¹, π⁻¹], Tᶜ⟩ / scale; permuting K's side is the same null
        null = torch.stack([(Kc[p][:, p] * Tc).sum() for p in perms]) / scale
        align.append(obs)
        pvals.append((1.0 + (null >= obs).sum().double()) / (n_perm + 1.0))
    return torch.stack(align), torch.stack(pvals)


def gated_weights(kernels: Sequence[Tensor], V: Tensor, base: Tensor, level: float = 0.05, n_perm: int = 200,
                  seed: int = 0) -> tuple[Tensor, dict]:
    """``base`` weights with the kernels that fail :func:`permutation_alignment_test` set to 0.

    A kernel passes when its smaller p-value over the two harmonics is at most ``level / 2``. The
    passing kernels' base weights are renormalised to sum 1; when none passes, ``base`` is returned
    unchanged (no kernel is shown to carry the yaw, so there is nothing to choose between).

    Returns:
        ``(weights, info)`` with ``info = {"alignment": (P, 2), "p": (P, 2), "passed": [bool] * P}``.
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"the gate's level must be in (0, 1), got {level!r}")
    tests = [permutation_alignment_test(k, V, n_perm, seed) for k in kernels]
    align = torch.stack([a for a, _ in tests])
    p = torch.stack([q for _, q in tests])
    passed = p.min(1).values <= level / 2
    base = base.to(torch.float64)
    if bool(passed.any()):
        w = torch.where(passed.to(base.device), base, torch.zeros_like(base))
        w = w / w.sum() if bool(w.sum() > 0) else passed.to(base) / passed.sum()
    else:
        w = base
    return w, {"alignment": align, "p": p, "passed": passed.tolist()}
