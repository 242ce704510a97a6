"""The ARD RBF kernel: a loop reference, the isotropic case, gradcheck, bad input."""

import math

import pytest
import torch

from rgbdpose.kernels import rbf_kernel
from rgbdpose.kernels.ard import ard_rbf_kernel


def _loop(za, zb, s):
    out = torch.zeros(len(za), len(zb), dtype=torch.float64)
    for a in range(len(za)):
        for b in range(len(zb)):
            out[a, b] = math.exp(-0.5 * sum(float((za[a, c] - zb[b, c]) / s[c]) ** 2 for c in range(len(s))))
    return out


def test_matches_a_loop_and_the_isotropic_kernel():
    za, zb = torch.randn(5, 3, dtype=torch.float64), torch.randn(4, 3, dtype=torch.float64)
    s = torch.tensor([0.5, 1.0, 3.0], dtype=torch.float64)
    torch.testing.assert_close(ard_rbf_kernel(za, zb, s), _loop(za, zb, s))
    torch.testing.assert_close(ard_rbf_kernel(za, zb, torch.full((3,), 1.7, dtype=torch.float64)), rbf_kernel(za, zb, 1.7))


def test_gradcheck():
    za = torch.randn(4, 3, dtype=torch.float64, requires_grad=True)
    zb = torch.randn(3, 3, dtype=torch.float64, requires_grad=True)
    s = torch.tensor([0.7, 1.2, 2.0], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(ard_rbf_kernel, (za, zb, s))


def test_bad_input():
    z = torch.randn(4, 3)
    with pytest.raises(ValueError, match=r"sigmas of shape \(3,\)"):
        ard_rbf_kernel(z, z, torch.ones(2))
    with pytest.raises(ValueError, match="positive finite"):
        ard_rbf_kernel(z, z, torch.tensor([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match=r"shape \(N, d\)"):
        ard_rbf_kernel(z[0], z, torch.ones(3))
