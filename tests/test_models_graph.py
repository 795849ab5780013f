"""Scene graphs: features, node types, dense/obstacle-only/gated edges, mixed batches, padding."""

import itertools
import math

import numpy as np
import pytest
import torch

from multinav.models.graph import build_graph, dense_edge_index, graph_from_batch
from multinav.world.batch import SceneBatch
from multinav.world.scenarios import Scenario


def random_scene(rng, nv, no):
    starts = np.c_[rng.uniform(-20, 20, (nv, 2)), rng.uniform(-3, 3, nv), rng.normal(size=nv)]
    targets = np.c_[rng.uniform(-20, 20, (nv, 2)), rng.uniform(-3, 3, nv)]
    obstacles = np.c_[rng.uniform(-20, 20, (no, 2)), rng.uniform(1, 3, no)]
    return Scenario(starts, targets, obstacles)


def flat(scenes):
    return dict(
        states=np.concatenate([s.starts for s in scenes]),
        targets=np.concatenate([s.targets for s in scenes]),
        n_vehicles=[s.n_vehicles for s in scenes],
        obstacles=np.concatenate([s.obstacles for s in scenes]).reshape(-1, 3),
        n_obstacles=[s.n_obstacles for s in scenes],
    )


def brute_edges(scenes, vehicle_edges=True, radius=None):
    """Edge set by definition, scene by scene with node offsets."""
    edges, offset = set(), 0
    for s in scenes:
        nv, n = s.n_vehicles, s.n_vehicles + s.n_obstacles
        pos = np.concatenate([s.starts[:, :2], s.obstacles[:, :2]])
        reach = np.concatenate([np.zeros(nv), s.obstacles[:, 2]])
        for i in range(nv):
            for j in range(n):
                if j == i or (not vehicle_edges and j < nv):
                    continue
                if radius is not None and np.linalg.norm(pos[j] - pos[i]) - reach[j] > radius:
                    continue
                edges.add((offset + j, offset + i))
        offset += n
    return edges


def test_features_and_node_types():
    rng = np.random.default_rng(0)
    s = random_scene(rng, 2, 2)
    g = build_graph(**flat([s]))
    x = g.x.double().numpy()
    for i in range(2):
        want = [*s.starts[i, :2], s.starts[i, 2], s.starts[i, 3], *s.targets[i], 0.0]
        np.testing.assert_allclose(x[i], want, atol=1e-5)
    for k in range(2):
        ox, oy, r = s.obstacles[k]
        np.testing.assert_allclose(x[2 + k], [ox, oy, 0, 0, ox, oy, 0, r], atol=1e-5)
    assert g.is_vehicle.tolist() == [True, True, False, False]
    assert g.node_type.tolist() == [0, 0, 1, 1]
    assert g.x.dtype == torch.float32


def test_obstacle_heading_options_and_wrapping():
    s = Scenario(np.array([[0, 0, 3 * math.pi, 1.0]]), np.array([[1, 1, -3.5]]),
                 np.array([[5, 5, 1.0], [6, 6, 2.0]]))  # fmt: skip
    g = build_graph(**flat([s]), obstacle_heading=np.array([0.5, 4.0]))
    x = g.x.double().numpy()
    assert x[0, 2] == pytest.approx(-math.pi, abs=1e-6)  # 3 pi wraps to -pi
    assert x[0, 6] == pytest.approx(-3.5 + 2 * math.pi, abs=1e-6)
    np.testing.assert_allclose(x[1:, 2], [0.5, 4.0 - 2 * math.pi], atol=1e-6)
    np.testing.assert_allclose(x[1:, 6], x[1:, 2])  # same angle in both heading slots
    drawn = build_graph(**flat([s]), obstacle_heading=np.random.default_rng(3)).x[1:, 2]
    again = build_graph(**flat([s]), obstacle_heading=np.random.default_rng(3)).x[1:, 2]
    assert torch.equal(drawn, again) and drawn.abs().max() <= math.pi and drawn[0] != drawn[1]
    with pytest.raises(ValueError, match="obstacle_heading"):
        build_graph(**flat([s]), obstacle_heading=np.zeros(3))


@pytest.mark.parametrize("vehicle_edges", [True, False])
def test_dense_edges_match_definition_on_a_mixed_batch(vehicle_edges):
    rng = np.random.default_rng(1)
    counts = [(1, 0), (3, 2), (1, 4), (2, 0), (6, 2), (4, 1)]
    scenes = [random_scene(rng, nv, no) for nv, no in counts]
    g = build_graph(**flat(scenes), vehicle_edges=vehicle_edges)
    src, dst = g.edge_index.tolist()
    assert len(set(zip(src, dst))) == g.num_edges  # no duplicates
    assert set(zip(src, dst)) == brute_edges(scenes, vehicle_edges)
    assert all(a <= b for a, b in itertools.pairwise(dst))  # sorted by target
    assert not g.is_vehicle[g.edge_index[1]].logical_not().any()  # obstacles receive nothing
    assert (g.batch[g.edge_index[0]] == g.batch[g.edge_index[1]]).all()
    expected = sum(nv * (nv - 1) + nv * no if vehicle_edges else nv * no for nv, no in counts)
    assert g.num_edges == expected
    assert g.batch.tolist() == sum(([b] * (nv + no) for b, (nv, no) in enumerate(counts)), [])


def test_distance_gate_matches_definition():
    rng = np.random.default_rng(2)
    scenes = [random_scene(rng, nv, no) for nv, no in [(8, 3), (5, 0), (1, 2)]]
    g = build_graph(**flat(scenes), radius=12.0)
    assert set(zip(*g.edge_index.tolist())) == brute_edges(scenes, radius=12.0)
    assert 0 < g.num_edges < build_graph(**flat(scenes)).num_edges
    with pytest.raises(ValueError, match="radius"):
        build_graph(**flat(scenes), radius=0.0)


def test_lone_vehicle_has_no_edges_and_cache_returns_same_topology():
    g = build_graph(np.zeros((1, 4)), np.ones((1, 3)), [1], np.zeros((0, 3)), [0])
    assert g.num_edges == 0 and g.edge_index.shape == (2, 0)
    a = dense_edge_index([3, 2], [1, 0])
    b = dense_edge_index(np.array([3, 2]), np.array([1, 0]))
    assert torch.equal(a, b)


def test_batch_graph_maps_back_to_padded_slots_with_holes():
    rng = np.random.default_rng(4)
    scenes = [random_scene(rng, nv, no) for nv, no in [(2, 1), (4, 0), (1, 3)]]
    batch = SceneBatch.from_scenarios(scenes)
    # punch a hole: scene 1, slot 1 becomes padding (non-prefix mask)
    vmask = batch.vehicle_mask.copy()
    vmask[1, 1] = False
    holed = SceneBatch(batch.states, batch.targets, vmask, batch.obstacles, batch.obstacle_mask)
    g = graph_from_batch(holed)
    assert g.num_scenes == 3 and g.slots == 4
    assert int(g.is_vehicle.sum()) == int(vmask.sum())
    # per-vehicle "value" = its x position; padding gets 0, real slots get their own x
    padded = g.to_padded(g.x[:, :1]).squeeze(-1).numpy()
    np.testing.assert_allclose(padded, np.where(vmask, holed.states[..., 0], 0.0), atol=1e-5)
    # the holed scene's graph equals the graph of the scene without that vehicle
    keep = [0, 2, 3]
    alone = Scenario(scenes[1].starts[keep], scenes[1].targets[keep], scenes[1].obstacles)
    ref = build_graph(**flat([scenes[0], alone, scenes[2]]))
    assert torch.equal(g.edge_index, ref.edge_index) and torch.equal(g.x, ref.x)


def test_bad_input_is_rejected_before_work():
    with pytest.raises(ValueError, match="counts sum"):
        build_graph(np.zeros((3, 4)), np.zeros((3, 3)), [2], np.zeros((0, 3)), [0])
    with pytest.raises(ValueError, match="shape"):
        build_graph(np.zeros((2, 3)), np.zeros((2, 3)), [2], np.zeros((0, 3)), [0])
    with pytest.raises(ValueError, match="one entry per scene"):
        build_graph(np.zeros((2, 4)), np.zeros((2, 3)), [1, 1], np.zeros((0, 3)), [0])
