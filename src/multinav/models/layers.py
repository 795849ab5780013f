"""Small building blocks shared by every architecture: a normalisation switch and Linear+norm.

The original normalises with BatchNorm everywhere, even over the edges inside the attention layer
and on the 2-dim output before tanh (ORIGINAL_IMPLEMENTATION.md section 10 item 21). ``norm``
selects ``"batch"`` (faithful), ``"layer"`` (per-row LayerNorm: independent of the batch
composition) or ``"none"``.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

Norm = Literal["batch", "layer", "none"]
NORMS: tuple[str, ...] = ("batch", "layer", "none")


def make_norm(kind: Norm, width: int) -> nn.Module:
    """A normalisation layer over the last axis of (rows, width) inputs."""
    if kind == "batch":
        return nn.BatchNorm1d(width)
    if kind == "layer":
        return nn.LayerNorm(width)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"norm must be one of {NORMS}, got {kind!r}")


class Dense(nn.Module):
    """``act(norm(W x + b))`` with ``act`` ReLU or the identity."""

    def __init__(self, in_channels: int, out_channels: int, norm: Norm, relu: bool = True):
        super().__init__()
        self.linear = nn.Linear(in_channels, out_channels)
        self.norm = make_norm(norm, out_channels)
        self.relu = relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.norm(self.linear(x))
        return torch.relu(h) if self.relu else h

    def extra_repr(self) -> str:
        return f"relu={self.relu}"
