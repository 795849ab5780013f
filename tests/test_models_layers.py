"""Per-layer tests on small graphs: shapes, attention, equivariance, lonely nodes, mixed batches."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from multinav.models.baselines import NodeLinear, edge_conv, transformer_conv
from multinav.models.gain import GAINConv
from multinav.models.graph import build_graph
from multinav.models.u_attention import UAttention, segment_softmax

C_IN, C_OUT = 6, 10

LAYERS = {
    "u_attention": lambda: UAttention(C_IN, C_OUT),
    "u_attention_k8": lambda: UAttention(C_IN, C_OUT, 8),
    "u_attention_no_concat": lambda: UAttention(C_IN, C_OUT, concat=False),
    "u_attention_no_unet": lambda: UAttention(C_IN, C_OUT, unet=False),
    "u_attention_layer_norm": lambda: UAttention(C_IN, C_OUT, norm="layer"),
    "u_attention_no_norm": lambda: UAttention(C_IN, C_OUT, norm="none"),
    "transformer": lambda: transformer_conv(C_IN, C_OUT),
    "edgeconv": lambda: edge_conv(C_IN, C_OUT),
    "gain": lambda: GAINConv(C_IN, C_OUT),
    "mlp": lambda: NodeLinear(C_IN, C_OUT),
}
ATTENTION = [k for k in LAYERS if k.startswith("u_attention")]


def randomise(module: nn.Module, seed: int = 0) -> nn.Module:
    """Random weights and BatchNorm statistics, so no layer is close to the identity."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.5)
        for m in module.modules():
            if isinstance(m, nn.BatchNorm1d):
                m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.3)
                m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
    return module.eval()


def toy_graph(counts=((3, 1),), seed=0, vehicle_edges=True):
    """Random node features (C_IN wide) on the dense scene graphs of ``counts``."""
    rng = np.random.default_rng(seed)
    nv = np.array([c[0] for c in counts])
    no = np.array([c[1] for c in counts])
    g = build_graph(np.zeros((nv.sum(), 4)), np.zeros((nv.sum(), 3)), nv,
                    np.ones((no.sum(), 3)), no, vehicle_edges=vehicle_edges)  # fmt: skip
    x = torch.from_numpy(rng.normal(size=(g.num_nodes, C_IN)).astype(np.float32))
    return x, g


@pytest.mark.parametrize("name", LAYERS)
def test_output_shape_and_no_nans(name):
    layer = randomise(LAYERS[name]())
    x, g = toy_graph(((3, 1), (2, 2)))
    out = layer(x, g.edge_index)
    assert out.shape == (g.num_nodes, C_OUT) and torch.isfinite(out).all()
    layer.train()
    out = layer(x, g.edge_index)  # train mode (BatchNorm over edges) works too
    out.sum().backward()
    assert all(p.grad is not None for p in layer.parameters() if p.requires_grad)


@pytest.mark.parametrize("name", LAYERS)
def test_permutation_equivariance(name):
    layer = randomise(LAYERS[name]())
    x, g = toy_graph(((4, 2), (2, 1)))
    perm = torch.from_numpy(np.random.default_rng(5).permutation(g.num_nodes))
    inverse = torch.empty_like(perm)
    inverse[perm] = torch.arange(perm.numel())
    # node k of the renumbered graph is node perm[k] of the original
    out = layer(x, g.edge_index)
    out_perm = layer(x[perm], inverse[g.edge_index])
    torch.testing.assert_close(out_perm, out[perm], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", LAYERS)
def test_mixed_batch_equals_each_scene_alone(name):
    layer = randomise(LAYERS[name]())
    counts = ((1, 0), (3, 2), (2, 0), (1, 3))
    x, g = toy_graph(counts, seed=1)
    batched = layer(x, g.edge_index)
    start = 0
    for nv, no in counts:
        n = nv + no
        _, alone = toy_graph(((nv, no),))
        torch.testing.assert_close(
            layer(x[start : start + n], alone.edge_index), batched[start : start + n],
            rtol=1e-4, atol=1e-5,
        )  # fmt: skip
        start += n


@pytest.mark.parametrize("name", ATTENTION)
def test_attention_is_a_softmax_over_incoming_edges(name):
    layer = randomise(LAYERS[name]())
    x, g = toy_graph(((4, 2), (1, 1)), vehicle_edges=True)
    out, att = layer(x, g.edge_index, return_attention=True)
    torch.testing.assert_close(out, layer(x, g.edge_index))
    assert torch.equal(att.edge_index, g.edge_index)
    target = g.edge_index[1]
    assert ((att.weights >= 0) & (att.weights <= 1)).all()
    for i in torch.nonzero(g.is_vehicle).flatten():
        mask = target == i
        assert att.weights[mask].sum().item() == pytest.approx(1.0, abs=1e-5)
        torch.testing.assert_close(att.weights[mask], torch.softmax(att.logits[mask], 0))


def test_u_attention_equals_a_loop_over_nodes_and_edges():
    """The layer's maths written out edge by edge from its own sub-layers (eval mode)."""
    layer = randomise(UAttention(C_IN, C_OUT, 8), seed=3)
    x, g = toy_graph(((3, 2),), seed=2)
    src, dst = g.edge_index.tolist()
    out = layer(x, g.edge_index)
    unet = layer.unet
    for i in range(g.num_nodes):
        want = layer.lin_root(x[i : i + 1])[0]
        js = [j for j, t in zip(src, dst) if t == i]
        logits, values = [], []
        for j in js:
            z = torch.cat([x[i], x[j] - x[i]])[None]
            e1 = unet.encoder1(z)
            e2 = unet.encoder2(e1)
            k = unet.key_out(torch.cat([unet.key_hidden(e2), e1], 1))[0]
            values.append(unet.value_out(torch.cat([unet.value_hidden(e2), e1], 1))[0])
            logits.append(torch.dot(layer.query_norm(z)[0], k) / math.sqrt(8))
        if js:
            alpha = torch.softmax(torch.stack(logits), 0)
            want = want + (alpha[:, None] * torch.stack(values)).sum(0)
        torch.testing.assert_close(out[i], want, rtol=1e-4, atol=1e-5)


def test_node_without_neighbours_gets_only_the_root_term():
    for make in (UAttention, lambda a, b: UAttention(a, b, unet=False)):
        layer = randomise(make(C_IN, C_OUT))
        x, g = toy_graph(((1, 0), (2, 1)))  # node 0: lone vehicle; node 3: obstacle
        out, att = layer(x, g.edge_index, return_attention=True)
        lonely = torch.tensor([0, 3])
        torch.testing.assert_close(out[lonely], layer.lin_root(x[lonely]))
        # an empty edge set everywhere: the layer is its root map
        empty = torch.zeros(2, 0, dtype=torch.long)
        out, att = layer(x, empty, return_attention=True)
        torch.testing.assert_close(out, layer.lin_root(x))
        assert att.weights.numel() == 0
    edge = randomise(edge_conv(C_IN, C_OUT))
    x, g = toy_graph(((1, 0), (2, 1)))
    assert edge(x, g.edge_index)[[0, 3]].abs().max() == 0  # max over nothing is 0


def test_neighbour_order_does_not_matter_and_weights_follow_softmax():
    logits = torch.tensor([0.3, 2.0, -1.0, 50.0, 49.0, 7.0])
    index = torch.tensor([0, 0, 0, 2, 2, 1])
    alpha = segment_softmax(logits, index, 4)
    torch.testing.assert_close(alpha[:3], torch.softmax(logits[:3], 0))
    torch.testing.assert_close(alpha[3:5], torch.softmax(logits[3:5], 0))
    assert alpha[5] == 1.0
    from torch_geometric.utils import softmax as pyg_softmax

    torch.testing.assert_close(alpha, pyg_softmax(logits, index, num_nodes=4))
    # large logits do not overflow
    assert torch.isfinite(segment_softmax(logits * 100, index, 4)).all()


def test_latent_width_is_explicit():
    assert UAttention(80, 160).latent == 160  # the checkpoint's K = C_out
    wide = UAttention(80, 160, 512)
    assert wide.unet.encoder1.linear.out_features == 256
    assert wide.unet.encoder2.linear.out_features == 512
    with pytest.raises(ValueError, match="widths"):
        UAttention(4, 4, 1)
