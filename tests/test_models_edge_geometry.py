"""The ``edge_geometry`` option: closed-form edge features in the receiver's frame, invariant
under rigid motions; U-Attention models and TransformerConv take them end to end; other models and
bad settings are refused."""

import copy
import math

import numpy as np
import pytest
import torch
from default_params import default_params_raw
from test_models_backbone import mixed_graph
from test_models_layers import randomise

from multinav.models.checkpoint import load_checkpoint, save_checkpoint
from multinav.models.graph import EDGE_GEOMETRY_FEATURES, build_graph, edge_geometry
from multinav.models.inference import compile_controller
from multinav.models.registry import build_model
from multinav.params import ConfigError, ModelParams, parse_params

GEOMETRY = ModelParams(edge_geometry=True)


def test_features_of_a_hand_made_scene():
    # vehicle 0 at (1, 1) heading north at 2 m/s; vehicle 1 at (1, 4) heading west at 1 m/s;
    # an obstacle of radius 1 at (4, 1)
    states = np.array([[1.0, 1.0, math.pi / 2, 2.0], [1.0, 4.0, math.pi, 1.0]])
    targets = np.zeros((2, 3))
    g = build_graph(states, targets, [2], np.array([[4.0, 1.0, 1.0]]), [1])
    features = edge_geometry(g.x, g.edge_index)
    rows = {(int(j), int(i)): f for (j, i), f in zip(g.edge_index.T, features, strict=True)}
    # j = 1 seen from i = 0: 3 m ahead; it drives to vehicle 0's left (west) at 1 m/s while 0 goes 2 m/s
    torch.testing.assert_close(rows[1, 0], torch.tensor([3.0, 0.0, 3.0, -2.0, 1.0]))
    # the obstacle seen from 0: 3 m to its right, 2 m from its edge, closing at 2 m/s
    torch.testing.assert_close(rows[2, 0], torch.tensor([0.0, -3.0, 2.0, -2.0, 0.0]))
    # vehicle 0 seen from 1 (heading west): 3 m to its left (south), driving north = to 1's right
    torch.testing.assert_close(rows[0, 1], torch.tensor([0.0, 3.0, 3.0, -1.0, -2.0]), atol=1e-6, rtol=0)
    assert (2, 1) in rows and len(rows) == 4  # obstacles receive no edges


def rigidly_moved(g, angle, shift):
    """The same scenes turned by ``angle`` about the origin and shifted by ``shift``."""
    c, s = math.cos(angle), math.sin(angle)
    x = g.x.clone()
    for cols in ((0, 1), (4, 5)):
        p = x[:, cols]
        x[:, cols[0]] = c * p[:, 0] - s * p[:, 1] + shift[0]
        x[:, cols[1]] = s * p[:, 0] + c * p[:, 1] + shift[1]
    x[:, [2, 6]] += angle
    return x


def test_features_are_invariant_under_a_rigid_motion():
    _, g = mixed_graph(3)
    before = edge_geometry(g.x, g.edge_index)
    after = edge_geometry(rigidly_moved(g, 2.1, (13.0, -7.0)), g.edge_index)
    torch.testing.assert_close(after, before, atol=1e-4, rtol=1e-5)
    # and the gap is the centre distance less the source's radius (brute force)
    src, dst = g.edge_index
    gap = (g.x[src, :2] - g.x[dst, :2]).norm(dim=1) - g.x[src, 7]
    torch.testing.assert_close(before[:, 2], gap)


def test_obstacle_heading_does_not_enter():
    _, g = mixed_graph(5)
    x = g.x.clone()
    x[~g.is_vehicle, 2] = torch.linspace(-3, 3, int((~g.is_vehicle).sum()))
    torch.testing.assert_close(edge_geometry(x, g.edge_index), edge_geometry(g.x, g.edge_index))


@pytest.mark.parametrize("name", ["agnn", "agnn_no_concat", "agnn_no_unet"])
def test_u_attention_models_use_the_geometry(name):
    torch.manual_seed(0)
    plain, model = build_model(name), build_model(name, GEOMETRY)
    assert model.num_parameters() > plain.num_parameters()
    conv = model.blocks[0].conv1
    assert conv.edge_channels == EDGE_GEOMETRY_FEATURES
    _, g = mixed_graph()
    out = model(g.x, g.edge_index)
    out.pow(2).sum().backward()
    assert all(p.grad is not None for p in model.parameters())
    # the layer refuses a call without the geometry it was built for
    h = torch.randn(g.num_nodes, conv.in_channels)
    with pytest.raises(ValueError, match="takes 5 edge attribute"):
        conv(h, g.edge_index)
    # and the geometry reaches the logits
    geometry = edge_geometry(g.x, g.edge_index)
    with torch.no_grad():
        a, _ = conv.eval().edge_terms(h, g.edge_index, geometry)
        b, _ = conv.edge_terms(h, g.edge_index, geometry + 1.0)
    assert not torch.allclose(a, b)


def test_checkpoint_round_trip_and_the_folded_eval_forward(tmp_path):
    model = randomise(build_model("agnn", GEOMETRY), seed=4)
    _, g = mixed_graph(1)
    with torch.no_grad():
        expected = model(g.x, g.edge_index)
    save_checkpoint(tmp_path / "m.pt", model, architecture="agnn", params=GEOMETRY)
    loaded, meta = load_checkpoint(tmp_path / "m.pt")
    assert meta["model_params"].edge_geometry
    torch.testing.assert_close(compile_controller(loaded)(g.x, g.edge_index), expected, rtol=1e-4, atol=2e-5)


def test_other_architectures_refuse_it():
    with pytest.raises(ValueError, match="edge_geometry is for .* only, not gain"):
        build_model("gain", GEOMETRY)


def test_config_allows_it_per_u_attention_architecture_only(tmp_path):
    raw = default_params_raw(tmp_path)
    ok = copy.deepcopy(raw)
    ok["architectures"] = {"agnn": {"edge_geometry": True}}
    params = parse_params(ok, "params.yaml")
    assert params.model_for("agnn").edge_geometry and not params.model_for("mlp").edge_geometry
    shared = copy.deepcopy(raw)
    shared["model"] = {**shared.get("model", {}), "edge_geometry": True}
    with pytest.raises(ConfigError, match="model.edge_geometry: edge geometry is for agnn, .*transformer only"):
        parse_params(shared, "params.yaml")
    wrong = copy.deepcopy(raw)
    wrong["architectures"] = {"edgeconv": {"edge_geometry": True}}
    with pytest.raises(ConfigError, match="architectures.edgeconv.edge_geometry"):
        parse_params(wrong, "params.yaml")


def test_transformer_conv_adds_the_geometry_to_key_and_value():
    torch.manual_seed(0)
    plain, model = build_model("transformer"), build_model("transformer", GEOMETRY)
    conv = model.blocks[0].conv1
    assert conv.lin_edge is not None and conv.lin_edge.in_channels == EDGE_GEOMETRY_FEATURES
    # one bias-free 5 -> C_out map per layer: two blocks of 80 -> 160 -> 80
    assert model.num_parameters() - plain.num_parameters() == 2 * EDGE_GEOMETRY_FEATURES * (160 + 80)
    _, g = mixed_graph(2)
    out = model(g.x, g.edge_index)
    out.pow(2).sum().backward()
    assert all(p.grad is not None for p in model.parameters())
    h = torch.randn(g.num_nodes, conv.in_channels)
    geometry = edge_geometry(g.x, g.edge_index)
    with torch.no_grad():
        assert not torch.allclose(
            conv(h, g.edge_index, edge_attr=geometry), conv(h, g.edge_index, edge_attr=geometry + 1)
        )
