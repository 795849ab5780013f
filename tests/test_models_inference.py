"""The folded eval-mode forward equals the module; the policy adapter maps scene batches to
controls of the right slots."""

import copy
from dataclasses import replace

import numpy as np
import pytest
import torch
from test_models_backbone import mixed_graph
from test_models_layers import randomise

from multinav.models.checkpoint import load_original
from multinav.models.graph import build_graph
from multinav.models.inference import DenseLayout, _FusedUAttention, compile_controller
from multinav.models.policy import Policy
from multinav.models.registry import build_model
from multinav.params import ModelParams
from multinav.world.batch import SceneBatch
from multinav.world.scenarios import Scenario


def module_eval(model, g):
    model.eval()
    with torch.no_grad():
        return model(g.x, g.edge_index)


@pytest.mark.parametrize(
    "params", [ModelParams(), ModelParams(norm="none"), ModelParams(latent=12, hidden=10)]
)
@pytest.mark.parametrize("vehicle_edges", [True, False])
def test_folded_forward_equals_the_module(params, vehicle_edges):
    model = randomise(build_model("agnn", params), seed=7)
    _, g = mixed_graph(2, vehicle_edges=vehicle_edges)
    fast = compile_controller(model)
    torch.testing.assert_close(fast(g.x, g.edge_index), module_eval(model, g), rtol=1e-4, atol=2e-5)
    # no edges at all: every node gets only its root terms
    bare = replace(g, edge_index=torch.zeros(2, 0, dtype=torch.long))
    torch.testing.assert_close(fast(bare.x, bare.edge_index), module_eval(model, bare),
                               rtol=1e-4, atol=2e-5)  # fmt: skip


def unsaturated(model):
    """``model`` whose decoder outputs are scaled into tanh's linear range, so that a difference
    anywhere before it shows in the controls (randomised weights saturate nearly every output)."""
    with torch.no_grad():
        h = None

        def grab(_, __, out):
            nonlocal h
            h = out

        handle = model.decoder.register_forward_hook(grab)
        _, g = mixed_graph(2)
        model(g.x, g.edge_index)
        handle.remove()
        scale = 0.5 / h.abs().max().item()
        last = model.decoder.norm if isinstance(model.decoder.norm, torch.nn.BatchNorm1d) else model.decoder.linear
        last.weight.mul_(scale)  # the decoder's last affine map: its output scales by `scale`
        last.bias.mul_(scale)
    return model


@pytest.mark.parametrize(
    "params",
    [ModelParams(edge_geometry=True), ModelParams(edge_geometry=True, norm="none"),
     ModelParams(edge_geometry=True, latent=12, hidden=10), ModelParams()],  # fmt: skip
)
def test_folded_forward_with_edge_geometry_equals_the_module_before_saturation(params):
    model = unsaturated(randomise(build_model("agnn", params), seed=7))
    _, g = mixed_graph(2)
    reference = module_eval(model, g)
    assert (reference.abs() < 0.9 * model.bounds).all()  # the comparison sees every difference
    torch.testing.assert_close(compile_controller(model)(g.x, g.edge_index), reference, rtol=1e-4, atol=2e-6)
    assert compile_controller(model).__qualname__.startswith("_fused_controller")  # the folded path ran


def uniform_graph(scenes, vehicles, obstacles, vehicle_edges, seed=0):
    rng = np.random.default_rng(seed)
    nv, no = np.full(scenes, vehicles), np.full(scenes, obstacles)
    v, o = scenes * vehicles, scenes * obstacles
    states = np.c_[rng.uniform(-20, 20, (v, 2)), rng.uniform(-3, 3, v), rng.normal(0, 3, v)]
    targets = np.c_[rng.uniform(-20, 20, (v, 2)), rng.uniform(-3, 3, v)]
    obstacle_rows = np.c_[rng.uniform(-20, 20, (o, 2)), rng.uniform(1, 3, o)]
    return build_graph(states, targets, nv, obstacle_rows, no, vehicle_edges=vehicle_edges)


@pytest.mark.parametrize("counts", [(3, 4, 2), (2, 6, 0), (2, 1, 3), (2, 1, 0), (1, 5, 1)])
@pytest.mark.parametrize("vehicle_edges", [True, False])
@pytest.mark.parametrize("params", [ModelParams(), ModelParams(norm="none", latent=12, hidden=10)])
def test_dense_layout_equals_the_module_without_listing_edges(counts, vehicle_edges, params, monkeypatch):
    model = unsaturated(randomise(build_model("agnn", params), seed=7))
    g = uniform_graph(*counts, vehicle_edges)
    # the module in float64: its float32 run is itself 3e-5 off on some of these graphs
    reference = module_eval(copy.deepcopy(model).double(), replace(g, x=g.x.double())).float()
    assert (reference.abs() < 0.9 * model.bounds).all()  # the comparison sees every difference
    fast = compile_controller(model)

    def listed(*_):
        raise AssertionError("the edge-list layer ran")

    monkeypatch.setattr(_FusedUAttention, "__call__", listed)  # only the dense layer may run
    out = fast(g.x, g.edge_index, DenseLayout(*counts, vehicle_edges))
    torch.testing.assert_close(out, reference, rtol=1e-4, atol=1e-5)


def test_dense_layout_of_the_checkpoint_and_the_policy_hint():
    model = load_original()
    g = uniform_graph(4, 5, 3, True, seed=2)
    fast = compile_controller(model)
    torch.testing.assert_close(fast(g.x, g.edge_index, DenseLayout(4, 5, 3)), module_eval(model, g),
                               rtol=1e-4, atol=2e-5)  # fmt: skip
    rng = np.random.default_rng(3)
    policy = Policy(model)
    uniform = SceneBatch.from_scenarios(scenes(rng, [(3, 2), (3, 2)]))
    assert policy.dense_layout(uniform) == DenseLayout(2, 3, 2, True)
    assert Policy(model, vehicle_edges=False).dense_layout(uniform) == DenseLayout(2, 3, 2, False)
    assert policy.dense_layout(SceneBatch.from_scenarios(scenes(rng, [(3, 2), (2, 2)]))) is None  # padded
    assert Policy(model, radius=5.0).dense_layout(uniform) is None  # a gated graph is listed


def test_folded_forward_of_the_checkpoint_and_snapshot_semantics():
    model = load_original()
    _, g = mixed_graph(3)
    fast = compile_controller(model)
    torch.testing.assert_close(fast(g.x, g.edge_index), module_eval(model, g), rtol=1e-4, atol=2e-5)
    model.train()
    fast(g.x, g.edge_index)
    compile_controller(model)
    assert model.training  # compiling and running never change the model's mode


@pytest.mark.parametrize("name", ["mlp", "gain", "agnn_no_unet"])
def test_other_architectures_fall_back_to_the_module(name):
    model = randomise(build_model(name), seed=8).train()
    _, g = mixed_graph(4)
    out = compile_controller(model)(g.x, g.edge_index)
    assert model.training
    torch.testing.assert_close(out, module_eval(model, g))


def scenes(rng, counts):
    out = []
    for nv, no in counts:
        starts = np.c_[rng.uniform(-15, 15, (nv, 2)), rng.uniform(-3, 3, nv), np.zeros(nv)]
        targets = np.c_[rng.uniform(-15, 15, (nv, 2)), rng.uniform(-3, 3, nv)]
        obstacles = np.c_[rng.uniform(-15, 15, (no, 2)), rng.uniform(1, 3, no)]
        out.append(Scenario(starts, targets, obstacles))
    return out


@pytest.mark.parametrize("name", ["original", "mlp"])
def test_policy_on_a_mixed_batch_equals_each_scene_alone(name):
    model = load_original() if name == "original" else randomise(build_model(name), seed=9)
    policy = Policy(model)
    rng = np.random.default_rng(5)
    batch_scenes = scenes(rng, [(1, 0), (6, 2), (3, 4), (2, 1)])
    controls = policy(SceneBatch.from_scenarios(batch_scenes))
    assert controls.shape == (4, 6, 2) and controls.dtype == np.float64
    for b, s in enumerate(batch_scenes):
        alone = policy(SceneBatch.from_scenarios([s]))[0]
        np.testing.assert_allclose(controls[b, : s.n_vehicles], alone, rtol=1e-4, atol=2e-5)
        assert (controls[b, s.n_vehicles :] == 0).all()  # padded slots
    assert np.abs(controls[..., 0]).max() <= 1 and np.abs(controls[..., 1]).max() <= 0.8 + 1e-7


def test_policy_variants_and_attention():
    model = load_original()
    rng = np.random.default_rng(6)
    batch = SceneBatch.from_scenarios(scenes(rng, [(3, 2)]))
    dense, sparse = Policy(model), Policy(model, vehicle_edges=False)
    assert dense.graph(batch).num_edges == 3 * 2 + 3 * 2 and sparse.graph(batch).num_edges == 6
    assert not np.allclose(dense(batch), sparse(batch))
    gated = Policy(model, radius=1e-3)  # nothing within reach: the graph has no edges
    assert gated.graph(batch).num_edges == 0
    graph, attention = dense.attention(batch)
    assert len(attention) == 4 and attention[0].weights.shape == (graph.num_edges,)
