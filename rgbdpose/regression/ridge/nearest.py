"""Pose as classification: the pose of the most similar training image.

The paper compares against Lai et al. (AAAI 2011), whose object-pose tree returns "the most
similar pose in the training set". ``NearestPose`` is the simplest honest stand-in for that
classification-style baseline (it is *not* the paper's tree): on a precomputed
test-vs-train similarity kernel it returns the targets of the training image with the
largest similarity. With unit-diagonal (cosine-normalised) kernels this is the nearest
neighbour in the kernel-induced distance d(a, b)² = K(a, a) + K(b, b) − 2K(a, b) = 2 − 2K(a, b).
"""

from __future__ import annotations

import torch

from rgbdpose.errors import NotFittedError

__all__ = ["NearestPose"]


class NearestPose:
    """1-nearest-neighbour regression on a precomputed similarity kernel.

    Example:
        >>> K = torch.eye(3)
        >>> V = torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
        >>> NearestPose().fit(K, V).predict(torch.tensor([[0.1, 0.9, 0.2]])).tolist()
        [[0.0, 1.0]]
    """

    def fit(self, K: torch.Tensor, V: torch.Tensor) -> "NearestPose":
        if K.ndim != 2 or K.shape[0] != K.shape[1]:
            raise ValueError(f"expected a square training kernel (n, n), got {tuple(K.shape)}")
        if V.ndim != 2 or V.shape[0] != K.shape[0]:
            raise ValueError(f"expected targets of shape ({K.shape[0]}, t), got {tuple(V.shape)}")
        self.targets_ = V.detach().clone()
        return self

    def predict(self, K_test: torch.Tensor) -> torch.Tensor:
        if not hasattr(self, "targets_"):
            raise NotFittedError("NearestPose is not fitted: call fit() before predict()")
        if K_test.ndim != 2 or K_test.shape[1] != self.targets_.shape[0]:
            raise ValueError(
                f"expected a test kernel of shape (m, {self.targets_.shape[0]}), got {tuple(K_test.shape)}"
            )
        # ties go to the lowest index (torch.argmax returns the first maximum)
        return self.targets_.to(K_test.device)[K_test.argmax(dim=1)]

    def to_state(self) -> dict:
        return {"targets": self.targets_.cpu()}

    @classmethod
    def from_state(cls, state: dict) -> "NearestPose":
        obj = cls()
        obj.targets_ = state["targets"]
        return obj
