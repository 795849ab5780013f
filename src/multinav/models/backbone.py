"""The controller backbone shared by every architecture (ORIGINAL_IMPLEMENTATION.md section 5.2).

With node width :math:`d` (80) and two graph layers per residual block widening to :math:`2d`::

    h_0 = ReLU(Norm(W_0 x))                                   8 -> d
    for each block (2 by default):
        u   = ReLU(Norm(conv_1(h, G)))                       d -> 2d
        h   = ReLU(Norm(conv_2(u, G)) + h)                   2d -> d
    y   = tanh(Norm(W_F h)) * [pedal_max, steer_max]          d -> 2

so the outputs respect the control box by construction (pedal in [-1, 1], steering in
[-0.8, 0.8] rad). The graph layers (``conv``) are the only thing that differs between the
architectures; the backbone decodes every node, vehicles and obstacles (the loss pushes the
obstacle outputs to 0, section 6). With ``edge_geometry`` (a deviation) every graph layer also
gets each edge's geometry in the receiving vehicle's frame, computed once from the raw node
features (:func:`multinav.models.graph.edge_geometry`).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from multinav.models import graph
from multinav.models.layers import Dense, Norm, make_norm
from multinav.models.u_attention import Attention

ConvFactory = Callable[[int, int], nn.Module]
"""``factory(in_channels, out_channels)`` -> a layer called as ``layer(x, edge_index)`` (and, in
a controller with ``edge_geometry``, with ``edge_attr=``)."""


class ResidualGraphBlock(nn.Module):
    """Two graph layers d -> 2d -> d, each followed by a norm, with a residual around both."""

    def __init__(self, conv: ConvFactory, width: int, inner: int, norm: Norm):
        super().__init__()
        self.conv1 = conv(width, inner)
        self.norm1 = make_norm(norm, inner)
        self.conv2 = conv(inner, width)
        self.norm2 = make_norm(norm, width)

    def forward(
        self,
        x: torch.Tensor,
        edge_index: torch.Tensor,
        attention: list[Attention] | None = None,
        edge_attr: torch.Tensor | None = None,
    ) -> torch.Tensor:
        h = torch.relu(self.norm1(_call(self.conv1, x, edge_index, attention, edge_attr)))
        h = self.norm2(_call(self.conv2, h, edge_index, attention, edge_attr))
        return torch.relu(h + x)


def _call(conv: nn.Module, x, edge_index, attention: list[Attention] | None, edge_attr) -> torch.Tensor:
    kwargs = {} if edge_attr is None else {"edge_attr": edge_attr}
    if attention is None:
        return conv(x, edge_index, **kwargs)
    out, att = conv(x, edge_index, return_attention=True, **kwargs)
    attention.append(att)
    return out


class GraphController(nn.Module):
    """The backbone around a graph layer; see the module docstring.

    Args:
        conv: factory of the graph layers.
        hidden: node width d.
        blocks: number of residual blocks (two graph layers each).
        norm: normalisation of the backbone (the graph layers get theirs from ``conv``).
        bounds: control bounds [pedal_max, steer_max] scaling the tanh.
        in_channels: node feature width (8).
        edge_geometry: feed every graph layer the edge geometry (the factory's layers must take
            ``edge_attr`` of width :data:`~multinav.models.graph.EDGE_GEOMETRY_FEATURES`).
        radius: the distance gate of the graphs this model is trained and run on
            (:func:`~multinav.models.graph.build_graph`; ``None``: the paper's dense graph). The
            network does not read it; whoever builds its graphs does.

    Shapes:
        x (num_nodes, 8), edge_index (2, E) -> controls (num_nodes, 2) for every node; with
        ``return_attention=True`` also one :class:`Attention` per graph layer.
    """

    def __init__(
        self,
        conv: ConvFactory,
        *,
        hidden: int = 80,
        blocks: int = 2,
        norm: Norm = "batch",
        bounds: tuple[float, float] = (1.0, 0.8),
        in_channels: int = 8,
        edge_geometry: bool = False,
        radius: float | None = None,
    ):
        super().__init__()
        self.edge_geometry, self.radius = edge_geometry, radius
        if hidden < 1 or blocks < 0:
            raise ValueError(f"hidden must be >= 1 and blocks >= 0, got {hidden}, {blocks}")
        self.encoder = Dense(in_channels, hidden, norm)
        self.blocks = nn.ModuleList(
            ResidualGraphBlock(conv, hidden, 2 * hidden, norm) for _ in range(blocks)
        )
        # BatchNorm on the 2-dim output is the original's; LayerNorm over two values would map
        # every node to +-1 before the tanh, so the other norms leave the output unnormalised.
        self.decoder = Dense(hidden, 2, norm if norm == "batch" else "none", relu=False)
        self.register_buffer("bounds", torch.tensor(bounds, dtype=torch.float32), persistent=False)

    @property
    def supports_attention(self) -> bool:
        return all(getattr(b.conv1, "supports_attention", False) for b in self.blocks)

    def forward(
        self, x: torch.Tensor, edge_index: torch.Tensor, return_attention: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, list[Attention]]:
        if return_attention and not self.supports_attention:
            raise ValueError(f"{type(self.blocks[0].conv1).__name__} returns no attention")
        attention: list[Attention] | None = [] if return_attention else None
        geometry = graph.edge_geometry(x, edge_index) if self.edge_geometry else None
        h = self.encoder(x)
        for block in self.blocks:
            h = block(h, edge_index, attention, geometry)
        controls = torch.tanh(self.decoder(h)) * self.bounds
        return (controls, attention) if return_attention else controls

    def num_parameters(self) -> int:
        """Trainable parameters (norm affine weights included, running statistics excluded)."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)
