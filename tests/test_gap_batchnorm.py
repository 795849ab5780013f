"""The released checkpoint's BatchNorm memory against a label set (reporting/gap_batchnorm.py):
statistics a layer was set to from the data itself show no shift; a moved running mean shows by
exactly as many standard deviations; the released weights read a label set."""

import numpy as np
import pytest
import torch
from synthetic_labels import synthetic_set

from multinav.models.graph import graph_from_batch
from multinav.models.registry import build_model
from multinav.params import ModelParams
from multinav.reporting.gap_batchnorm import batchnorm_shift


@pytest.fixture(scope="module")
def fitted():
    """An A-GNN whose every BatchNorm holds the statistics of the whole synthetic set: one
    train-mode pass over all of it as a single batch with momentum 1, each running variance then
    made the biased one that pass normalised with, so that eval mode computes what it computed."""
    data = synthetic_set(n_trajectories=6, steps=5, seed=2)
    torch.manual_seed(0)
    model = build_model("agnn", ModelParams(hidden=16))
    norms = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm1d)]
    rows = {}
    for m in norms:
        m.momentum = 1.0
        m.register_forward_hook(lambda m, inputs, _: rows.update({m: inputs[0].shape[0]}))
    model.train()
    index = np.arange(len(data))
    graph = graph_from_batch(data.scenes(index), obstacle_heading=data.obstacle_heading[data.obstacle_mask])
    with torch.no_grad():
        model(graph.x, graph.edge_index)
        for m in norms:
            m.running_var *= (rows[m] - 1) / rows[m]
            m._forward_hooks.clear()
    return model, data


def test_statistics_taken_from_the_data_itself_show_no_shift(fitted):
    model, data = fitted
    rows = batchnorm_shift(model, data, samples=len(data), batch_size=7)  # batches of any size pool alike
    assert len(rows) == sum(isinstance(m, torch.nn.BatchNorm1d) for m in model.modules())
    for row in rows:
        assert row["max_shift"] < 1e-4, row
        assert row["min_ratio"] == pytest.approx(1.0, abs=1e-3) and row["max_ratio"] == pytest.approx(1.0, abs=1e-3)


def test_a_channel_the_running_variance_calls_dead_is_left_out(fitted):
    import copy

    model, data = fitted
    dead = copy.deepcopy(model)
    first = next(m for m in dead.modules() if isinstance(m, torch.nn.BatchNorm1d))
    first.running_var[:3] = 1e-40  # as the released key layers: a unit that saw a constant input
    first.running_mean[:3] = 5.0  # far from what it receives: it would be a shift of ~1e20 σ
    row, *_ = batchnorm_shift(dead, data, samples=len(data))
    assert row["live_channels"] == row["channels"] - 3
    assert row["max_shift"] < 1e-4
    first.running_var[:] = 1e-40
    assert batchnorm_shift(dead, data, samples=len(data))[0] == {"layer": row["layer"], "channels": row["channels"],
                                                                 "live_channels": 0}  # fmt: skip


def test_a_running_mean_moved_by_two_deviations_reads_as_a_shift_of_two(fitted):
    import copy

    model, data = fitted
    moved = copy.deepcopy(model)
    first = next(m for m in moved.modules() if isinstance(m, torch.nn.BatchNorm1d))
    first.running_mean += 2.0 * (first.running_var + first.eps).sqrt()
    row = batchnorm_shift(moved, data, samples=len(data))[0]
    assert row["median_shift"] == pytest.approx(2.0, abs=1e-4)
    assert row["max_shift"] == pytest.approx(2.0, abs=1e-4)
    assert row["median_ratio"] == pytest.approx(batchnorm_shift(model, data, samples=len(data))[0]["median_ratio"])


def test_the_released_checkpoint_reads_a_sample_of_the_set():
    from multinav.models.checkpoint import load_original

    data = synthetic_set(n_trajectories=4, steps=5, seed=3)
    rows = batchnorm_shift(load_original(), data, samples=10, seed=1)
    assert rows[0]["channels"] > 0 and all(np.isfinite(r["median_shift"]) for r in rows)
    assert rows == batchnorm_shift(load_original(), data, samples=10, seed=1)  # seeded
    with pytest.raises(ValueError, match="no BatchNorm"):
        batchnorm_shift(torch.nn.Linear(2, 2), data)


def test_a_variant_records_where_its_labels_sit_in_the_released_checkpoints_layers(tmp_path):
    from test_label_stage import make_inputs

    from multinav.expert.labeling import run_labeling
    from multinav.models.checkpoint import load_original
    from multinav.reporting.gap_batchnorm import labels_batchnorm
    from multinav.reporting.variants import training_budget
    from multinav.training.imitation_set import load_imitation_set

    _, params, scenarios = make_inputs(tmp_path)
    run_labeling(params, scenarios, tmp_path / "labels", progress=False)
    record = labels_batchnorm(tmp_path / "labels", seed=4)
    data, _ = load_imitation_set(tmp_path / "labels", seed=4)  # the headings training draws with seed 4
    assert record == {"samples": len(data), "dead_variance": 1e-6,
                      "layers": batchnorm_shift(load_original(), data, seed=4)}
    (tmp_path / "models").mkdir()
    assert training_budget(tmp_path / "models", tmp_path / "labels", seed=4)["labels"]["batchnorm"] == record


def test_the_section_names_the_first_layer_that_departs_or_says_none_does():
    from multinav.reporting.training_gap import batchnorm_section

    def layer(name, shift, ratio):
        return {"layer": name, "channels": 4, "live_channels": 2, "median_shift": shift, "median_ratio": ratio}

    near = {"samples": 20_000, "layers": [layer("encoder.norm", 0.1, 1.1), layer("blocks.0.norm", 0.2, 0.9)]}
    dead = {"layer": "blocks.0.key.norm", "channels": 4, "live_channels": 0}  # no statistics to read
    far = {"samples": 500, "layers": [layer("encoder.norm", 0.1, 1.1), dead, layer("blocks.0.norm", 0.2, 2.5),
                                      layer("blocks.1.norm", 0.9, 1.0)]}  # fmt: skip
    title, _, table, first, second = batchnorm_section({"near": ("expert", near), "far": ("teacher", far)})
    assert title.startswith("## ")
    assert "| `near` | expert | 20,000 | 2 | 0.20 σ (`blocks.0.norm`) | 0.90-1.10 | 0 |" in table
    assert "| `far` | teacher | 500 | 3 | 0.90 σ (`blocks.1.norm`) | 1.00-2.50 | 2 |" in table
    assert "no layer departs" in first and "within 0.20 σ" in first
    assert "2 of 3 layers depart; the first is `blocks.0.norm`, median shift 0.20 σ, median variance ratio 2.50" \
        in second
    assert batchnorm_section({}) == []
