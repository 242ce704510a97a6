"""The CNN-RGBD network (:class:`PoseCNN`), its predictions in degrees and its checkpoints."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .inputs import RGBD_CHANNELS

__all__ = ["PoseCNN", "predict_cnn", "to_state", "from_state", "check_crops", "resolve_device"]

_STATE_FORMAT = "rgbdpose.PoseCNN/1"


def check_crops(x) -> None:
    """Raise unless ``x`` is a non-empty (N, C, H, W) tensor."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"expected x to be a torch.Tensor, got {type(x).__name__}")
    if x.ndim != 4:
        raise ValueError(f"expected x of shape (N, C, H, W), got {tuple(x.shape)}")
    if x.shape[0] == 0:
        raise ValueError("x is empty")


def resolve_device(device) -> torch.device:
    """``device`` as a :class:`torch.device`; CUDA only where it is available."""
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device='cuda' was asked for, but torch.cuda.is_available() is False")
    return dev


def _block(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class PoseCNN(nn.Module):
    """Small conv net: RGB-D crop -> unit vector ``(cos θ, sin θ)``, one network per category.

    Four conv-BN-ReLU blocks with stride 2 (widths w, 2w, 4w, 4w), global average pooling,
    and a two-layer MLP head.

    Args:
        in_channels: input planes (6 for :func:`prepare_rgbd`'s default output).
        width: channels of the first block.
        head_dim: hidden units of the head.

    Shape:
        x: (B, in_channels, H, W). Output: (B, 2) unit vectors.

    Example:
        >>> PoseCNN(6, width=8)(torch.rand(3, 6, 32, 32)).shape
        torch.Size([3, 2])
    """

    def __init__(self, in_channels: int = len(RGBD_CHANNELS), width: int = 32, head_dim: int = 64) -> None:
        super().__init__()
        for name, v in (("in_channels", in_channels), ("width", width), ("head_dim", head_dim)):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"expected {name} to be an int >= 1, got {v!r}")
        self.in_channels = in_channels
        self.width = width
        self.head_dim = head_dim
        w = width
        self.features = nn.Sequential(
            _block(in_channels, w, 2),
            _block(w, 2 * w, 2),
            _block(2 * w, 4 * w, 2),
            _block(4 * w, 4 * w, 2),
        )
        self.head = nn.Sequential(nn.Linear(4 * w, head_dim), nn.ReLU(inplace=True), nn.Linear(head_dim, 2))

    def config(self) -> dict:
        """The constructor arguments, as plain types."""
        return dict(in_channels=self.in_channels, width=self.width, head_dim=self.head_dim)

    def raw(self, x: torch.Tensor) -> torch.Tensor:
        """The unnormalised (B, 2) output of the head."""
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected x of shape (B, {self.in_channels}, H, W), got {tuple(x.shape)}")
        return self.head(self.features(x).mean(dim=(2, 3)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        v = self.raw(x)
        # eps keeps the normalisation differentiable at a zero output.
        return v / v.norm(dim=1, keepdim=True).clamp_min(1e-6)


@torch.no_grad()
def predict_cnn(model: PoseCNN, x: torch.Tensor, batch_size: int = 128, device=None) -> np.ndarray:
    """Predicted yaw in degrees.

    Args:
        model: a trained :class:`PoseCNN` (put in eval mode here).
        x: (N, C, H, W) crops.
        batch_size: images per forward pass.
        device: where to run (the model is moved there); None = the model's device.

    Returns:
        (N,) float64 numpy array in [0, 360).
    """
    if not isinstance(model, PoseCNN):
        raise TypeError(f"expected a PoseCNN, got {type(model).__name__}")
    check_crops(x)
    if x.shape[1] != model.in_channels:
        raise ValueError(f"expected x of shape (N, {model.in_channels}, H, W), got {tuple(x.shape)}")
    if not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"expected batch_size to be an int >= 1, got {batch_size!r}")
    dev = next(model.parameters()).device if device is None else resolve_device(device)
    model = model.to(dev)
    was_training = model.training
    model.eval()
    outs = []
    for i in range(0, x.shape[0], batch_size):
        xb = x[i : i + batch_size].float().to(dev)
        outs.append(model.raw(xb).double().cpu())
    model.train(was_training)
    v = torch.cat(outs).numpy()
    deg = np.mod(np.rad2deg(np.arctan2(v[:, 1], v[:, 0])), 360.0)
    return np.where(deg >= 360.0, 0.0, deg)  # mod can round a tiny negative up to 360


def to_state(model: PoseCNN, meta: dict | None = None) -> dict:
    """A plain-typed checkpoint (config + CPU state_dict), loadable with ``weights_only=True``.

    Args:
        model: the network.
        meta: optional plain-typed extras (e.g. prepare_rgbd settings, the chosen lr).
    """
    if not isinstance(model, PoseCNN):
        raise TypeError(f"expected a PoseCNN, got {type(model).__name__}")
    return {
        "format": _STATE_FORMAT,
        "config": model.config(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "meta": dict(meta or {}),
    }


def from_state(state: dict, device="cpu") -> PoseCNN:
    """Rebuild a :class:`PoseCNN` from :func:`to_state`'s dict (strict load, eval mode)."""
    if not isinstance(state, dict) or state.get("format") != _STATE_FORMAT:
        got = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"expected a {_STATE_FORMAT} state dict, got {got!r}")
    config = dict(state["config"])
    # a state may name a category embedding switched off (n_categories=0): the network is the same
    if config.pop("n_categories", 0) != 0:
        raise ValueError("this PoseCNN state has a category embedding, which PoseCNN no longer supports")
    config.pop("embed_dim", None)
    model = PoseCNN(**config)
    model.load_state_dict(state["state_dict"], strict=True)
    return model.to(resolve_device(device)).eval()
