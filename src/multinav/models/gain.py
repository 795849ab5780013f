"""The GAIN baseline layer: graph attention isomorphism (Liu et al., IV 2022), as the released code
reads it (ORIGINAL_IMPLEMENTATION.md section 5.4)."""

from __future__ import annotations

import torch
from torch import nn

from multinav.models.layers import Dense, Norm


class SelfAttentionBlock(nn.Module):
    r"""SAB(a -> b): :math:`\mathrm{MLP}(\mathrm{GAT}(x, G)) + S x` with a one-head PyG ``GATConv``
    (self-loops added), a two-layer MLP (b -> b -> b, Linear + norm + ReLU each) and :math:`S`
    the identity if a = b, else a Linear map."""

    def __init__(self, in_channels: int, out_channels: int, norm: Norm):
        super().__init__()
        from torch_geometric.nn import GATConv

        self.gat = GATConv(in_channels, out_channels)
        self.mlp = nn.Sequential(
            Dense(out_channels, out_channels, norm), Dense(out_channels, out_channels, norm)
        )
        same = in_channels == out_channels
        self.lin_skip = nn.Identity() if same else nn.Linear(in_channels, out_channels)

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.gat(x, edge_index)) + self.lin_skip(x)


class GAINConv(nn.Module):
    r"""Graph attention isomorphism layer :math:`C_{in} \to C_{out}`:

    .. math::
        n_i = \sum_{j \in \mathcal{N}(i)} x_j, \qquad
        x'_i = \mathrm{SAB}_{out}\big(\mathrm{SAB}_{skip}((1 + \epsilon)\, x)_i
               + \mathrm{SAB}_{nb}(n)_i\big)

    with a learnable scalar :math:`\epsilon` (initially 0). The sum has no self term; a node
    without incoming edges has :math:`n_i = 0`. The SABs' MLP width is :math:`C_{out}` (the
    original asks for 512 and gets :math:`C_{out}` through the same precedence slip as
    U-Attention).

    Shapes: x (num_nodes, C_in), edge_index (2, E) -> (num_nodes, C_out).
    """

    def __init__(self, in_channels: int, out_channels: int, norm: Norm = "batch"):
        super().__init__()
        self.eps = nn.Parameter(torch.zeros(1))
        self.sab_neighbour = SelfAttentionBlock(in_channels, out_channels, norm)
        self.sab_skip = SelfAttentionBlock(in_channels, out_channels, norm)
        self.sab_out = SelfAttentionBlock(out_channels, out_channels, norm)

    def forward(self, x: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
        source, target = edge_index
        neighbours = torch.zeros_like(x).index_add_(0, target, x[source])
        h = self.sab_skip((1 + self.eps) * x, edge_index)
        return self.sab_out(h + self.sab_neighbour(neighbours, edge_index), edge_index)
