"""Graph layers of the baselines (ORIGINAL_IMPLEMENTATION.md section 5.4), behind the common
``layer(x, edge_index)`` call of :mod:`multinav.models.backbone`.

* ``transformer``: PyG ``TransformerConv(C_in, C_out, heads=1, concat=False)``: softmax over the
  neighbours of <W_q x_i, W_k x_j> / sqrt(C_out), message W_v x_j, root term W_r x_i + b.
* ``edgeconv``: PyG ``EdgeConv(Linear(2 C_in -> C_out))`` with max aggregation,
  x'_i = max_j W [x_i || x_j - x_i] + b; a node without incoming edges gets 0 and no root term.
* ``mlp`` ("No Graph"): :class:`NodeLinear`, x'_i = W x_i + b; edges are ignored, so the model is a
  per-node MLP (what U-Attention reduces to on an empty edge set).

torch_geometric is imported lazily (it costs about 1.5 s), so the A-GNN path never pays for it.
"""

from __future__ import annotations

import torch
from torch import nn


class NodeLinear(nn.Module):
    """x'_i = W x_i + b, ignoring the edges (the "No Graph" / MLP baseline)."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.lin_root = nn.Linear(in_channels, out_channels)

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor | None = None) -> torch.Tensor:
        return self.lin_root(x)


def transformer_conv(in_channels: int, out_channels: int, edge_dim: int | None = None) -> nn.Module:
    """With ``edge_dim`` (the ``edge_geometry`` option) PyG adds W_e e_ij to the key and the value."""
    from torch_geometric.nn import TransformerConv

    return TransformerConv(in_channels, out_channels, heads=1, concat=False, edge_dim=edge_dim)


def edge_conv(in_channels: int, out_channels: int) -> nn.Module:
    from torch_geometric.nn import EdgeConv

    return EdgeConv(nn.Linear(2 * in_channels, out_channels), aggr="max")
