r"""Fast eval-mode forward of the A-GNN: normalisations folded away, algebra re-associated.

:func:`compile_controller` turns a :class:`GraphController` into a plain function
``(x, edge_index) -> controls`` that computes the same numbers as the module in eval mode (to
float32 rounding) with about half the arithmetic and a third of the tensor operations. It is a
frozen snapshot of the weights: compile again after changing them.

For a U-Attention layer (``concat`` and ``unet``, BatchNorm or no norm) in eval mode every norm
is an affine map, so it folds into the preceding Linear (and the block norm after the layer into
the layer's output maps). With :math:`z = [x_i \| x_j - x_i]` and the query
:math:`q = a \odot z + c`, two more identities move work from edges to nodes:

* the first encoder layer is affine in :math:`z`, hence :math:`W z = A x_i + B x_j` with node-level
  products :math:`A x`, :math:`B x` gathered per edge;
* the logit :math:`\langle q, k \rangle` with :math:`k = W_h h + W_e e_1 + b` (h the key decoder's
  hidden layer) equals :math:`\langle u_{ij}, [h \| e_1 \| 1] \rangle` where
  :math:`u_{ij} = U x_i + V x_j + u_0` is again a sum of gathered node-level products: the key
  decoder's output layer never runs;
* the value's output layer is linear, so it commutes with the attention-weighted sum and runs
  once per node: :math:`\sum_j \alpha_{ij} (W f_{ij} + b) = W (\sum_j \alpha_{ij} f_{ij}) + b`.

The softmax is aggregated unnormalised, :math:`\sum_j e^{l_{ij} - m_i} [f_{ij} \| 1]`, whose last
column is the denominator (at least 1 wherever a node has incoming edges, 0 elsewhere).

Biases ride on constant columns: :math:`[e_1 \| 1]` carries the second encoder layer's bias, and
that layer gains a column that is always 1 (ReLU of 1), which carries the key and value hidden
layers' biases. Every per-edge product is then a plain matrix product.

**Dense scenes.** Where a batch is S scenes of the same counts (n_v vehicles, n_o obstacles) on
the paper's dense graph (or its obstacle-only variant), the caller passes
:class:`DenseLayout` and the edges are never listed: the per-edge sums become a broadcast
(S, n_v, n, .) of target rows plus source rows, the softmax runs along the source axis with the
self-pair masked, and the aggregation is one batched matrix product. The numbers are those of the
edge list (to float32 rounding); at 50 vehicles and 25 obstacles a layer runs about twice as fast,
because no gather, scatter or concatenation touches the E-sized tensors.

Folded weights of magnitude below 1e-30 are set to 0, and softmax terms below exp(-80) relative
to a node's largest are raised to exp(-80); both changes are far below float32 resolution. The
released checkpoint holds 245,039 float32 *subnormal* values (about half of its parameters:
units that weight decay drove towards 0), and subnormal arithmetic is many times slower on x86
CPUs: the unfolded module runs the checkpoint about 5x slower than the same network with normal
weights unless ``torch.set_flush_denormal(True)`` is set.

With ``edge_geometry`` the per-edge attributes :math:`g_{ij}` are a third part of :math:`z`:
they add :math:`G g_{ij}` to the first encoder layer and :math:`Q g_{ij}` to :math:`u_{ij}`,
one small per-edge product each. Other architectures (and LayerNorm) fall back to the module
itself under ``torch.inference_mode``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from multinav.models.backbone import GraphController
from multinav.models.layers import Dense
from multinav.models.u_attention import UAttention

_F64 = torch.float64


@dataclass(frozen=True)
class DenseLayout:
    """A hint that a graph is S scenes of ``vehicles`` vehicles then ``obstacles`` obstacles
    each, with the dense edges (``vehicle_edges``) or only the obstacle -> vehicle ones."""

    scenes: int
    vehicles: int
    obstacles: int
    vehicle_edges: bool = True

    @property
    def nodes(self) -> int:
        return self.vehicles + self.obstacles

    @property
    def first_source(self) -> int:
        """The first node of a scene that sends edges (vehicles too, or only the obstacles)."""
        return 0 if self.vehicle_edges else self.vehicles

    @property
    def degree(self) -> int:
        """Incoming edges of every vehicle."""
        return self.nodes - 1 if self.vehicle_edges else self.obstacles


Forward = Callable[..., torch.Tensor]
"""``forward(x, edge_index, dense=None) -> controls``; ``dense`` a :class:`DenseLayout` hint
that ``edge_index`` is that layout's (a forward may ignore it)."""


class NotFoldable(Exception):
    """The module has a part (LayerNorm, another layer type) that cannot be folded."""


def _norm_affine(norm: nn.Module, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(scale, shift) of an eval-mode norm as the affine map y = scale * x + shift."""
    if isinstance(norm, nn.Identity):
        return torch.ones(width, dtype=_F64), torch.zeros(width, dtype=_F64)
    if isinstance(norm, nn.BatchNorm1d) and norm.track_running_stats:
        scale = norm.running_var.to(_F64).add(norm.eps).rsqrt()
        shift = -norm.running_mean.to(_F64) * scale
        if norm.affine:
            scale, shift = scale * norm.weight.to(_F64), shift * norm.weight.to(_F64)
            shift = shift + norm.bias.to(_F64)
        return scale, shift
    raise NotFoldable(f"cannot fold {type(norm).__name__}")


def _fold(dense: Dense) -> tuple[torch.Tensor, torch.Tensor]:
    """(W, b) in float64 with the norm folded in: norm(W0 x + b0) = W x + b."""
    scale, shift = _norm_affine(dense.norm, dense.linear.out_features)
    w = dense.linear.weight.to(_F64) * scale[:, None]
    b = dense.linear.bias.to(_F64) * scale + shift
    return w, b


_NEGLIGIBLE = 1e-30


def _to_float32(t: torch.Tensor) -> torch.Tensor:
    """float32 copy with negligible entries (|w| < 1e-30, subnormals included) set to 0."""
    t = t.to(torch.float32).contiguous()
    return t.masked_fill_(t.abs() < _NEGLIGIBLE, 0.0)


class _FusedUAttention:
    """One U-Attention layer followed by the block norm, folded (see the module docstring)."""

    def __init__(self, conv: UAttention, post_norm: nn.Module):
        if not (conv.concat and conv.use_unet):
            raise NotFoldable("only the full U-Attention layer is folded")
        c, cv, k, ge = conv.in_channels, conv.out_channels, conv.latent, conv.edge_channels
        half, h1, h2 = k // 2, (2 * c + ge) // 2, cv // 2
        unet = conv.unet
        e1w, e1b = _fold(unet.encoder1)
        e2w, e2b = _fold(unet.encoder2)
        khw, khb = _fold(unet.key_hidden)
        kow, kob = _fold(unet.key_out)
        vhw, vhb = _fold(unet.value_hidden)
        vow, vob = _fold(unet.value_out)
        qa, qc = _norm_affine(conv.query_norm, 2 * c + ge)
        s_post, t_post = _norm_affine(post_norm, cv)
        rw = conv.lin_root.weight.to(_F64) * s_post[:, None]
        rb = conv.lin_root.bias.to(_F64) * s_post + t_post

        # Per-edge features f = [kh, e1, 1, vh]: the logit reads its first part, the
        # aggregation its last part [e1, 1, vh] (whose constant column sums the softmax terms).
        # Rows of g are the functionals applied to q, aligned with [kh, e1, 1].
        g = torch.cat([kow[:, :h1].T, kow[:, h1:].T, kob[None]]) / math.sqrt(k)
        a1, a2, a3 = qa[:c], qa[c : 2 * c], qa[2 * c :]
        u_i = g[:, :c] * a1 - g[:, c : 2 * c] * a2  # q = [a1 x_i; a2 (x_j - x_i); a3 g_ij] + c
        u_j = g[:, c : 2 * c] * a2
        u_0 = g @ qc
        # Node-level product columns: [target part (e1 pre, const 1, u) | source part | root].
        width = half + 1 + u_i.shape[0]
        one_row = torch.zeros(1, c, dtype=_F64)
        w_target = torch.cat([e1w[:, :c] - e1w[:, c : 2 * c], one_row, u_i])
        b_target = torch.cat([e1b, torch.ones(1, dtype=_F64), u_0])
        w_source = torch.cat([e1w[:, c : 2 * c], one_row, u_j])
        # Edge attributes (edge geometry) enter both sums directly, per edge: (E, ge) @ (ge, width).
        w_edge = torch.cat([e1w[:, 2 * c :], torch.zeros(1, ge, dtype=_F64), g[:, 2 * c :] * a3])
        w_node = torch.cat([w_target, w_source, rw])
        b_node = torch.cat([b_target, torch.zeros(width, dtype=_F64), rb])
        # e2 reads [e1, 1], its bias on the constant column, and gains an output that is always 1
        always_one = torch.zeros(1, half + 1, dtype=_F64)
        always_one[0, half] = 1.0
        e2w = torch.cat([torch.cat([e2w, e2b[:, None]], 1), always_one])
        # the key and value hidden layers read [e2, 1], their biases on the constant column
        kvw = torch.cat([torch.cat([khw, vhw]), torch.cat([khb, vhb])[:, None]], 1)
        vo = torch.cat([vow[:, h2:], vob[:, None], vow[:, :h2]], 1) * s_post[:, None]

        f32 = _to_float32
        self.w_node_t, self.b_node = f32(w_node.T), f32(b_node)
        self.e2w_t, self.kvw_t, self.vo_t = f32(e2w.T), f32(kvw.T), f32(vo.T)
        self.w_edge_t = f32(w_edge.T) if ge else None
        self.width, self.half, self.h1 = width, half, h1

    def _edge_features(self, per_edge: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(logits, e1 = [e1, 1], kv) of edges whose node-level sums are ``per_edge`` (E, width)."""
        h1, half = self.h1, self.half
        e1 = per_edge[:, : half + 1].relu_()
        u = per_edge[:, half + 1 :]
        kv = (e1 @ self.e2w_t).relu_() @ self.kvw_t
        kv.relu_()
        logits = torch.linalg.vecdot(u[:, :h1], kv[:, :h1]) + torch.linalg.vecdot(u[:, h1:], e1)
        return logits, e1, kv

    def __call__(self, x: torch.Tensor, source: torch.Tensor, target: torch.Tensor,
                 edge_attr: torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
        n, w, h1, half = x.shape[0], self.width, self.h1, self.half
        node = torch.addmm(self.b_node, x, self.w_node_t)
        per_edge = node[:, :w].index_select(0, target) + node[:, w : 2 * w].index_select(0, source)
        if self.w_edge_t is not None:
            per_edge.addmm_(edge_attr, self.w_edge_t)
        logits, e1, kv = self._edge_features(per_edge)
        peak = logits.new_full((n,), -math.inf).scatter_reduce_(0, target, logits, "amax")
        # exp(-80) ~ 2e-35 is already negligible next to the peak's 1; clamping keeps the
        # weights out of the subnormal range, where CPU arithmetic is slow
        ex = (logits - peak.index_select(0, target)).clamp_min_(-80.0).exp_()[:, None]
        agg = x.new_zeros(n, half + 1 + kv.shape[1] - h1)
        agg[:, : half + 1].index_add_(0, target, e1 * ex)
        agg[:, half + 1 :].index_add_(0, target, kv[:, h1:] * ex)
        agg = agg / agg[:, half : half + 1].clamp_min(1.0)
        return torch.addmm(node[:, 2 * w :], agg, self.vo_t)

    def dense(self, x: torch.Tensor, layout: DenseLayout) -> torch.Tensor:
        """The layer on the edges of ``layout`` (see the module docstring), without listing them."""
        w, h1, half = self.width, self.h1, self.half
        s, nv, first = layout.scenes, layout.vehicles, layout.first_source
        node = torch.addmm(self.b_node, x, self.w_node_t)
        out = node[:, 2 * w :]
        if layout.degree == 0:
            return out.contiguous()
        nodes = node.view(s, layout.nodes, -1)
        sources = layout.nodes - first
        per_edge = nodes[:, :nv, None, :w] + nodes[:, None, first:, w : 2 * w]  # (s, nv, sources, w)
        logits, e1, kv = self._edge_features(per_edge.view(-1, w))
        logits = logits.view(s, nv, sources)
        if layout.vehicle_edges:
            self_pair = torch.eye(nv, sources, dtype=torch.bool)
            logits.masked_fill_(self_pair, -math.inf)
        ex = (logits - logits.amax(2, keepdim=True)).clamp_min_(-80.0).exp_()
        if layout.vehicle_edges:
            ex.masked_fill_(self_pair, 0.0)
        ex = ex.unsqueeze(2)  # (s, nv, 1, sources): one batched product per vehicle
        agg = torch.cat([(ex @ e1.view(s, nv, sources, -1)).squeeze(2),
                         (ex @ kv[:, h1:].reshape(s, nv, sources, -1)).squeeze(2)], 2)  # fmt: skip
        agg = agg / agg[..., half : half + 1]
        out = out.contiguous().view(s, layout.nodes, -1)
        out[:, :nv] += agg @ self.vo_t
        return out.view(s * layout.nodes, -1)


def _fused_controller(model: GraphController) -> Forward:
    from multinav.models.graph import edge_geometry

    enc_w, enc_b = (_to_float32(t) for t in _fold(model.encoder))
    dec_w, dec_b = (_to_float32(t) for t in _fold(model.decoder))
    enc_w_t, dec_w_t = enc_w.T.contiguous(), dec_w.T.contiguous()
    layers = []
    for block in model.blocks:
        if not (isinstance(block.conv1, UAttention) and isinstance(block.conv2, UAttention)):
            raise NotFoldable(f"{type(block.conv1).__name__} is not folded")
        layers.append((_FusedUAttention(block.conv1, block.norm1),
                       _FusedUAttention(block.conv2, block.norm2)))  # fmt: skip
    bounds = model.bounds.detach().clone()
    with_geometry = model.edge_geometry

    def forward(x: torch.Tensor, edge_index: torch.Tensor, dense: DenseLayout | None = None) -> torch.Tensor:
        with torch.inference_mode():
            if dense is not None and not with_geometry:
                run = lambda layer, h: layer.dense(h, dense)  # noqa: E731
            else:
                source, target = edge_index[0].contiguous(), edge_index[1].contiguous()
                geometry = edge_geometry(x, edge_index) if with_geometry else None
                run = lambda layer, h: layer(h, source, target, geometry)  # noqa: E731
            h = torch.addmm(enc_b, x, enc_w_t).relu_()
            for first, second in layers:
                u = run(first, h).relu_()
                h = run(second, u).add_(h).relu_()
            return torch.addmm(dec_b, h, dec_w_t).tanh_().mul_(bounds)

    return forward


def compile_controller(model: GraphController) -> Forward:
    """An eval-mode forward ``(x, edge_index, dense=None) -> controls (num_nodes, 2)`` for
    ``model`` (on the CPU): folded for U-Attention with BatchNorm or no norm (without listing the
    edges where ``dense`` describes them and the model has no edge geometry), the module itself
    otherwise."""
    was_training = model.training
    model.eval()
    try:
        return _fused_controller(model)
    except NotFoldable:
        pass
    finally:
        model.train(was_training)

    def forward(x: torch.Tensor, edge_index: torch.Tensor, dense: DenseLayout | None = None) -> torch.Tensor:
        training = model.training
        model.eval()
        try:
            with torch.inference_mode():
                return model(x, edge_index)
        finally:
            model.train(training)

    return forward
