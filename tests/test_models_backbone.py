"""The backbone and the registry: every architecture builds, runs, respects the control box, and
has the parameter count that the layer formulas of ORIGINAL_IMPLEMENTATION.md section 5 give."""

import numpy as np
import pytest
import torch
from test_models_layers import randomise
from torch import nn

from multinav.models.graph import build_graph
from multinav.models.registry import ARCHITECTURES, TRAINABLE, build_model, parameter_counts
from multinav.params import ModelParams, load_params


# ---------------------------------------------------------------- parameter counts by formula
def linear(a, b):
    return a * b + b


def dense(a, b):  # Linear + BatchNorm affine
    return linear(a, b) + 2 * b


def u_attention(c_in, c_out, k=None, concat=True, unet=True):
    k = c_out if k is None else k
    d, h = (2 * c_in if concat else c_in), k // 2
    if not unet:
        return 2 * linear(d, k) + linear(d, c_out) + linear(c_in, c_out)
    net = dense(d, h) + dense(h, k) + dense(k, d // 2) + dense(d // 2 + h, d)
    net += dense(k, c_out // 2) + dense(c_out // 2 + h, c_out)
    return net + 2 * d + linear(c_in, c_out)  # query BatchNorm and the root map


def gat(a, b):  # PyG GATConv, one head: lin (no bias), att_src, att_dst, bias
    return a * b + 3 * b


def sab(a, b):
    return gat(a, b) + 2 * dense(b, b) + (0 if a == b else linear(a, b))


LAYER_COUNTS = {
    "agnn": u_attention,
    "agnn_no_concat": lambda a, b: u_attention(a, b, concat=False),
    "agnn_no_unet": lambda a, b: u_attention(a, b, unet=False),
    "transformer": lambda a, b: 4 * linear(a, b),  # query, key, value, root
    "edgeconv": lambda a, b: linear(2 * a, b),
    "mlp": linear,
    "gain": lambda a, b: 2 * sab(a, b) + sab(b, b) + 1,
}


def backbone(layer, d=80, blocks=2):
    return dense(8, d) + blocks * (layer(d, 2 * d) + 2 * 2 * d + layer(2 * d, d) + 2 * d) + dense(d, 2)


def test_parameter_counts_match_the_layer_formulas():
    assert u_attention(80, 160) == 117_840 and u_attention(160, 80) == 118_080  # section 5.3
    expected = {name: backbone(LAYER_COUNTS[name]) for name in TRAINABLE}
    expected["original"] = 473_846
    assert expected["agnn"] == 473_846
    assert parameter_counts() == expected
    small = ModelParams(hidden=16, blocks=1, latent=8)
    assert build_model("agnn", small).num_parameters() == backbone(
        lambda a, b: u_attention(a, b, 8), d=16, blocks=1
    )


def mixed_graph(seed=0, vehicle_edges=True):
    rng = np.random.default_rng(seed)
    counts = [(1, 0), (3, 2), (2, 4), (6, 2)]
    nv, no = np.array(counts).T
    states = np.c_[rng.uniform(-20, 20, (nv.sum(), 2)), rng.uniform(-3, 3, nv.sum()),
                   rng.normal(0, 3, nv.sum())]  # fmt: skip
    targets = np.c_[rng.uniform(-20, 20, (nv.sum(), 2)), rng.uniform(-3, 3, nv.sum())]
    obstacles = np.c_[rng.uniform(-20, 20, (no.sum(), 2)), rng.uniform(1, 3, no.sum())]
    return counts, build_graph(states, targets, nv, obstacles, no, vehicle_edges=vehicle_edges)


@pytest.mark.parametrize("name", TRAINABLE)
def test_every_architecture_runs_in_both_modes_within_the_control_box(name):
    torch.manual_seed(0)
    model = build_model(name)
    _, g = mixed_graph()
    out = model(g.x, g.edge_index)  # train mode: BatchNorm on batch statistics
    assert out.shape == (g.num_nodes, 2)
    out.pow(2).sum().backward()
    assert all(p.grad is not None for p in model.parameters())
    model.eval()
    with torch.no_grad():
        out = model(g.x * 10, g.edge_index)
    assert torch.isfinite(out).all()
    assert out[:, 0].abs().max() <= 1.0 and out[:, 1].abs().max() <= 0.8 + 1e-7


@pytest.mark.parametrize("name", TRAINABLE)
def test_mixed_batch_equals_each_scene_alone(name):
    model = randomise(build_model(name), seed=1)
    model.eval()
    counts, g = mixed_graph(1)
    with torch.no_grad():
        batched = model(g.x, g.edge_index)
        start = 0
        for b, (nv, no) in enumerate(counts):
            n = nv + no
            alone = build_graph(np.zeros((nv, 4)), np.zeros((nv, 3)), [nv], np.ones((no, 3)), [no])
            torch.testing.assert_close(
                model(g.x[g.batch == b], alone.edge_index), batched[start : start + n],
                rtol=1e-4, atol=1e-5,
            )  # fmt: skip
            start += n


def test_renumbering_vehicles_permutes_the_controls():
    model = randomise(build_model("agnn"), seed=2).eval()
    rng = np.random.default_rng(3)
    states = np.c_[rng.uniform(-9, 9, (5, 2)), rng.uniform(-3, 3, 5), rng.normal(size=5)]
    targets = np.c_[rng.uniform(-9, 9, (5, 2)), rng.uniform(-3, 3, 5)]
    obstacles = np.array([[0.0, 1.0, 2.0], [4.0, -3.0, 1.0]])
    perm = rng.permutation(5)
    with torch.no_grad():
        g = build_graph(states, targets, [5], obstacles, [2])
        gp = build_graph(states[perm], targets[perm], [5], obstacles[::-1], [2])
        out, out_p = model(g.x, g.edge_index), model(gp.x, gp.edge_index)
    torch.testing.assert_close(out_p[:5], out[:5][perm], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out_p[5:], out[5:].flip(0), rtol=1e-4, atol=1e-5)


def test_attention_of_every_layer_and_the_error_for_layers_without():
    model = randomise(build_model("agnn"), seed=4)
    _, g = mixed_graph()
    with torch.no_grad():
        out, att = model(g.x, g.edge_index, return_attention=True)
        torch.testing.assert_close(out, model(g.x, g.edge_index))
    assert len(att) == 4 and all(a.weights.shape == (g.num_edges,) for a in att)
    with pytest.raises(ValueError, match="no attention"):
        build_model("gain")(g.x, g.edge_index, return_attention=True)


def test_mlp_ignores_edges_and_bounds_scale_the_output():
    model = randomise(build_model("mlp", bounds=(2.0, 0.5)), seed=5)
    _, g = mixed_graph()
    with torch.no_grad():
        with_edges = model(g.x, g.edge_index)
        without = model(g.x, torch.zeros(2, 0, dtype=torch.long))
    torch.testing.assert_close(with_edges, without)
    assert with_edges[:, 0].abs().max() <= 2.0 and with_edges[:, 1].abs().max() <= 0.5
    assert with_edges[:, 0].abs().max() > 1.0  # the bound really scales


@pytest.mark.parametrize(
    "params",
    [ModelParams(latent=16), ModelParams(norm="layer"), ModelParams(norm="none", hidden=12),
     ModelParams(blocks=1, hidden=8, latent=4)],  # fmt: skip
)
def test_model_params_variants(params):
    _, g = mixed_graph()
    for name in ("agnn", "agnn_no_concat", "agnn_no_unet", "gain"):
        model = build_model(name, params).eval()
        with torch.no_grad():
            assert model(g.x, g.edge_index).shape == (g.num_nodes, 2)
        assert len(model.blocks) == params.blocks


@pytest.mark.parametrize("arch", TRAINABLE)
def test_the_norm_key_picks_the_normalisation_of_every_layer(arch):
    counts = {}
    for norm in ("batch", "layer", "none"):
        modules = list(build_model(arch, ModelParams(norm=norm)).modules())
        counts[norm] = tuple(sum(isinstance(m, kind) for m in modules) for kind in (nn.BatchNorm1d, nn.LayerNorm))
    assert counts["batch"][0] > 0 and counts["batch"][1] == 0
    # the same layers, less the output layer (LayerNorm over the two controls would fix them at +-1)
    assert counts["layer"] == (0, counts["batch"][0] - 1)
    assert counts["none"] == (0, 0)


def test_layer_norm_does_not_normalise_the_two_output_values():
    # LayerNorm over 2 values gives +-1 for every node, so the controls would all be +-tanh(1) * bound
    _, g = mixed_graph()
    torch.manual_seed(0)
    model = build_model("agnn", ModelParams(norm="layer")).eval()
    with torch.no_grad():
        pedal = model(g.x, g.edge_index)[:, 0].abs()
    assert not torch.allclose(pedal, torch.full_like(pedal, float(np.tanh(1.0))), atol=1e-3)


def test_unknown_architecture_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown architecture 'agnnn'.*agnn"):
        build_model("agnnn")
    assert set(ARCHITECTURES) == set(TRAINABLE) | {"original"}


def test_cli_prints_every_parameter_count(capsys, params_file):
    from multinav.cli import main

    assert main(["params", "--params", str(params_file)]) == 0
    lines = capsys.readouterr().out.splitlines()
    printed = {line.split()[0]: int(line.split()[1].replace(",", "")) for line in lines}
    params = load_params(params_file)
    assert printed == {a: build_model(a, params.model_for(a)).num_parameters() for a in ARCHITECTURES}
