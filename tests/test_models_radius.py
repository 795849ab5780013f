"""``model.radius`` reaches every place a model's graph is built: training, evaluation, runtime."""

import numpy as np
import torch
from synthetic_labels import synthetic_set

from multinav.evaluation.controllers import load_controller
from multinav.models.graph import graph_from_batch
from multinav.models.registry import build_model
from multinav.params import ModelParams, WorldParams
from multinav.training.imitation_set import vehicle_controls
from multinav.training.loop import imitation_loss
from multinav.training.resume import save_training_checkpoint

GATE = 4.0


def _pair(arch="agnn"):
    torch.manual_seed(0)
    dense = build_model(arch, ModelParams(hidden=8))
    gated = build_model(arch, ModelParams(hidden=8, radius=GATE))
    gated.load_state_dict(dense.state_dict())
    return dense.eval(), gated.eval()


def _far_apart_samples(data):
    """Samples with at least one vehicle pair or obstacle beyond the gate: where the graphs differ."""
    dense = graph_from_batch(data.scenes(np.arange(len(data))))
    gated = graph_from_batch(data.scenes(np.arange(len(data))), radius=GATE)
    assert gated.num_edges < dense.num_edges  # the data has edges the gate drops
    return data


def test_the_gate_changes_the_training_loss_and_the_controls():
    data = _far_apart_samples(synthetic_set())
    dense, gated = _pair()
    index = np.arange(len(data))
    with torch.no_grad():
        loss_dense = imitation_loss(dense, data, index, 1.0, torch.device("cpu"))[0]
        loss_gated = imitation_loss(gated, data, index, 1.0, torch.device("cpu"))[0]
    assert not torch.isclose(loss_dense, loss_gated)
    a, b = vehicle_controls(dense, data), vehicle_controls(gated, data)
    assert not np.allclose(a[data.vehicle_mask], b[data.vehicle_mask])


def test_an_evaluated_checkpoint_runs_on_the_gated_graph_it_was_trained_on(tmp_path):
    data = synthetic_set()
    dense, gated = _pair()
    save_training_checkpoint(tmp_path / "best.pt", gated, "agnn", ModelParams(hidden=8, radius=GATE), {})
    policy, alone = load_controller("agnn", tmp_path, WorldParams())
    assert policy.radius == GATE and alone.radius == GATE
    batch = data.scenes(np.arange(len(data)))
    want = graph_from_batch(batch, radius=GATE)
    assert torch.equal(policy.graph(batch).edge_index, want.edge_index)
    with torch.no_grad():
        expected = want.to_padded(gated(want.x, want.edge_index)[want.is_vehicle]).numpy()
    np.testing.assert_allclose(policy(batch)[data.vehicle_mask], expected[data.vehicle_mask], atol=1e-5)
