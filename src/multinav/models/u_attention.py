"""The U-Attention graph layer of the A-GNN and its two ablations (plain torch scatter ops)."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from multinav.models.layers import Dense, Norm, make_norm


class Attention(NamedTuple):
    """Attention of one layer: per edge of ``edge_index`` (2, E), the pre-softmax ``logits`` (E,)
    and the ``weights`` (E,), which sum to 1 over the incoming edges of every node that has any."""

    edge_index: torch.Tensor
    logits: torch.Tensor
    weights: torch.Tensor


def segment_softmax(logits: torch.Tensor, index: torch.Tensor, num_nodes: int) -> torch.Tensor:
    r"""Softmax of ``logits`` (E,) within the groups given by ``index`` (E,) (the target nodes):
    :math:`\alpha_e = \exp(l_e - m_i) / \sum_{e': i(e') = i} \exp(l_{e'} - m_i)` with
    :math:`m_i = \max_{e': i(e') = i} l_{e'}` for stability."""
    peak = logits.new_full((num_nodes,), -math.inf)
    peak = peak.scatter_reduce(0, index, logits.detach(), "amax", include_self=True)
    ex = (logits - peak[index]).exp()
    total = logits.new_zeros(num_nodes).index_add_(0, index, ex)
    return ex / total[index]


class UNet(nn.Module):
    r"""Shared encoder with a key decoder and a value decoder, joined by a U-Net skip.

    For an edge input :math:`z \in \mathbb{R}^D`, latent width :math:`K` and value width
    :math:`C`, with every ``[...]`` a Linear + norm (+ ReLU where marked):

    .. math::
        e_1 = \mathrm{ReLU}[z]_{K/2}, \quad e_2 = \mathrm{ReLU}[e_1]_K, \\
        k = [\,\mathrm{ReLU}[e_2]_{D/2} \,\|\, e_1\,]_D, \quad
        v = [\,\mathrm{ReLU}[e_2]_{C/2} \,\|\, e_1\,]_C.

    The decoders' output layers have no activation.
    """

    def __init__(self, in_channels: int, latent: int, value_channels: int, norm: Norm):
        super().__init__()
        d, half = in_channels, latent // 2
        self.encoder1 = Dense(d, half, norm)
        self.encoder2 = Dense(half, latent, norm)
        self.key_hidden = Dense(latent, d // 2, norm)
        self.key_out = Dense(d // 2 + half, d, norm, relu=False)
        self.value_hidden = Dense(latent, value_channels // 2, norm)
        self.value_out = Dense(value_channels // 2 + half, value_channels, norm, relu=False)

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        e1 = self.encoder1(z)
        e2 = self.encoder2(e1)
        key = self.key_out(torch.cat([self.key_hidden(e2), e1], 1))
        value = self.value_out(torch.cat([self.value_hidden(e2), e1], 1))
        return key, value


class UAttention(nn.Module):
    r"""U-Attention graph layer (Ma, Khan, Cremers, ITSC 2023, arXiv:2307.16727, Eq. 3 and
    supplementary VII-A; ORIGINAL_IMPLEMENTATION.md section 5.3).

    For every edge :math:`j \to i` the edge input concatenates the receiving node with the
    neighbour's offset, :math:`z_{ij} = [x_i \,\|\, x_j - x_i] \in \mathbb{R}^{2C_{in}}`. The query
    is the normalised input itself, key and value come from a :class:`UNet` on it:

    .. math::
        q_{ij} = \mathrm{Norm}(z_{ij}), \qquad (k_{ij}, v_{ij}) = \mathrm{UNet}(z_{ij}), \\
        \alpha_{ij} = \operatorname{softmax}_{j \in \mathcal{N}(i)}
            \frac{\langle q_{ij}, k_{ij} \rangle}{\sqrt{K}}, \qquad
        x'_i = W x_i + b + \sum_{j \in \mathcal{N}(i)} \alpha_{ij} v_{ij}.

    A node without incoming edges gets only the root term :math:`W x_i + b`. The softmax (not the
    supplementary's plain ratio) and the 1/sqrt(K) scale follow the released code.

    Ablations (supplementary Table II):

    * ``concat=False`` ("remove concatenation"): :math:`q = \mathrm{Norm}(x_i)`,
      :math:`(k, v) = \mathrm{UNet}(x_j)` with the U-Net sized for :math:`C_{in}`;
    * ``unet=False`` ("remove U-Net"): :math:`q = W_q z`, :math:`k = W_k z` (width K) and
      :math:`v = W_v z` with plain Linear maps;
    * both: TransformerConv with one head.

    Args:
        in_channels: :math:`C_{in}`.
        out_channels: :math:`C_{out}`.
        latent_channels: :math:`K`, the U-Net latent width (and the width of q, k without the
            U-Net). ``None`` means :math:`K = C_{out}`, what the released checkpoint uses (its
            code asks for 512, but an operator-precedence slip drops it; section 10 item 1).
        norm: normalisation inside the layer (``"batch"`` in the original, over edges).
        concat, unet: the ablation switches above.
        edge_channels: width of per-edge attributes ``edge_attr`` appended to the edge input
            (and, without ``concat``, to both the query and the key input); 0, the paper's layer,
            takes none. The backbone's ``edge_geometry`` option uses it.

    Shapes:
        x (num_nodes, C_in), edge_index (2, E) [source; target], edge_attr (E, edge_channels)
        -> (num_nodes, C_out), and with ``return_attention=True`` also an :class:`Attention`.
    """

    supports_attention = True

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        latent_channels: int | None = None,
        *,
        norm: Norm = "batch",
        concat: bool = True,
        unet: bool = True,
        edge_channels: int = 0,
    ):
        super().__init__()
        latent = out_channels if latent_channels is None else latent_channels
        if latent < 2 or out_channels < 2:
            raise ValueError(f"latent and output widths must be >= 2, got {latent}, {out_channels}")
        self.in_channels, self.out_channels, self.latent = in_channels, out_channels, latent
        self.concat, self.use_unet, self.edge_channels = concat, unet, edge_channels
        edge_width = (2 * in_channels if concat else in_channels) + edge_channels
        if unet:
            self.query_norm = make_norm(norm, edge_width)
            self.unet = UNet(edge_width, latent, out_channels, norm)
        else:
            self.lin_query = nn.Linear(edge_width, latent)
            self.lin_key = nn.Linear(edge_width, latent)
            self.lin_value = nn.Linear(edge_width, out_channels)
        self.lin_root = nn.Linear(in_channels, out_channels)

    def edge_terms(
        self, x: torch.Tensor, edge_index: torch.Tensor, edge_attr: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-edge logits (E,) and values (E, C_out)."""
        source, target = edge_index
        x_i, x_j = x[target], x[source]
        if (edge_attr is None) != (self.edge_channels == 0):
            raise ValueError(f"this layer takes {self.edge_channels} edge attribute(s); got "
                             f"{'none' if edge_attr is None else edge_attr.shape[1]}")  # fmt: skip
        extra = [] if edge_attr is None else [edge_attr]
        if self.concat:
            z = torch.cat([x_i, x_j - x_i, *extra], 1)
            query_in, key_in = z, z
        else:
            query_in, key_in = torch.cat([x_i, *extra], 1), torch.cat([x_j, *extra], 1)
        if self.use_unet:
            query = self.query_norm(query_in)
            key, value = self.unet(key_in)
        else:
            query, key, value = self.lin_query(query_in), self.lin_key(key_in), self.lin_value(key_in)
        logits = (query * key).sum(1) / math.sqrt(self.latent)
        return logits, value

    def forward(
        self,
        x: torch.Tensor,
        edge_index: torch.Tensor,
        return_attention: bool = False,
        edge_attr: torch.Tensor | None = None,
    ) -> torch.Tensor | tuple[torch.Tensor, Attention]:
        out = self.lin_root(x)
        if edge_index.shape[1] == 0:
            empty = x.new_zeros(0)
            return (out, Attention(edge_index, empty, empty)) if return_attention else out
        logits, value = self.edge_terms(x, edge_index, edge_attr)
        target = edge_index[1]
        weights = segment_softmax(logits, target, x.shape[0])
        out = out.index_add(0, target, weights[:, None] * value)
        return (out, Attention(edge_index, logits, weights)) if return_attention else out

    def extra_repr(self) -> str:
        return (
            f"{self.in_channels}, {self.out_channels}, latent={self.latent}, "
            f"concat={self.concat}, unet={self.use_unet}"
            + (f", edge_channels={self.edge_channels}" if self.edge_channels else "")
        )
