"""Training snapshots (train.snapshot_every) and the curve stage that evaluates them."""

import json
import os
import re
import subprocess
import sys

import mlflow
import pytest
import torch
import yaml
from default_params import REPO, default_params_raw
from synthetic_labels import synthetic_set

from multinav.data.scenario_sets import draw_split, scenarios_to_table, write_scenarios
from multinav.evaluation.controllers import evaluate_controller
from multinav.evaluation.metrics import headline
from multinav.models.checkpoint import load_checkpoint
from multinav.params import Combination, LayoutParams, parse_params
from multinav.training.run import run_training


@pytest.fixture
def trained(tmp_path, monkeypatch):
    """An A-GNN trained 3 epochs with a snapshot every 2nd, and 2 x 2 test scenarios."""
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.chdir(tmp_path)
    raw = default_params_raw(tmp_path)
    raw["train"].update(max_epochs=3, batch_size=64, snapshot_every=2)
    raw["model"].update(hidden=16)
    raw["evaluate"].update(max_steps=30, batch_size=4, scenarios_per_combination=2, n_jobs=1, step_efficiency=False)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    run_training("agnn", parse_params(raw), synthetic_set(), "abc", tmp_path / "models" / "agnn", log=lambda _: None)
    combos = [Combination(vehicles=v, obstacles=o, scenarios=2) for v, o in [(1, 1), (2, 0)]]
    write_scenarios(scenarios_to_table("test", list(draw_split("test", combos, 0, LayoutParams()))),
                    tmp_path / "test.parquet")  # fmt: skip
    return raw


def curve(tmp_path):
    return subprocess.run(
        [sys.executable, str(REPO / "pipeline" / "curve.py"), "--arch", "agnn", "--params", "params.yaml",
         "--scenarios", "test.parquet", "--models", "models/agnn", "--out", "curve.json"],
        cwd=tmp_path, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(REPO / "src")})  # fmt: skip


def test_snapshots_hold_the_weights_of_their_epoch(trained, tmp_path):
    folder = tmp_path / "models" / "agnn"
    assert sorted(p.name for p in (folder / "snapshots").iterdir()) == ["epoch_0002.pt"]
    model, meta = load_checkpoint(folder / "snapshots" / "epoch_0002.pt")
    history = json.loads((folder / "history.json").read_text())
    assert meta["extra"]["epoch"] == 2 and meta["extra"]["val_loss"] == history["val_loss"][1]
    assert meta["extra"]["samples_train"] > 0
    last = load_checkpoint(folder / "last.pt")[0].state_dict()
    assert not all(torch.equal(v, last[k]) for k, v in model.state_dict().items())  # epoch 3 moved on


def test_the_snapshot_cadence_changes_no_weight_and_a_training_resumes_across_it(trained, tmp_path):
    trained["train"]["snapshot_every"] = 1
    logged = []
    run_training("agnn", parse_params(trained), synthetic_set(), "abc", tmp_path / "models" / "agnn", log=logged.append)
    assert any("training had finished" in line for line in logged)


def test_the_curve_stage_evaluates_each_snapshot_once(trained, tmp_path):
    first = curve(tmp_path)
    assert first.returncode == 0, first.stderr
    points = json.loads((tmp_path / "curve.json").read_text())
    (entry,) = points.values()
    snapshot = tmp_path / "models" / "agnn" / "snapshots" / "epoch_0002.pt"
    params = parse_params(trained)
    from multinav.data.scenario_sets import read_scenarios

    rows = {r.key: r.summary for r in evaluate_controller(
        "agnn", snapshot, params.evaluate, params.world, read_scenarios(tmp_path / "test.parquet"))}  # fmt: skip
    assert entry["success"] == pytest.approx(headline(rows)["success"], abs=1e-6)
    assert entry["row_success"] == pytest.approx({k: row["success_to_goal"] for k, row in rows.items()}, abs=1e-6)
    assert set(entry["row_success"]) == {"v1_o1", "v2_o0"}
    assert entry["epoch"] == 2 and entry["sample_passes"] == 2 * entry["samples_train"]
    before = (tmp_path / "curve.json").read_bytes()
    again = curve(tmp_path)
    assert again.returncode == 0 and "epoch_0002: success" not in again.stdout  # nothing re-evaluated
    assert (tmp_path / "curve.json").read_bytes() == before
    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("evaluate").experiment_id], "tags.stage = 'curve'")
    assert runs and [m.step for m in client.get_metric_history(runs[0].info.run_id, "curve/success")] == [2]


def test_a_training_without_snapshots_gets_an_empty_curve_without_loading_torch(tmp_path):
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(default_params_raw(tmp_path)))
    (tmp_path / "test.parquet").write_bytes(b"")  # never read: there is nothing to evaluate
    (tmp_path / "models" / "agnn").mkdir(parents=True)
    (tmp_path / "curve.json").write_text('{"epoch_0002": {}}\n')  # a snapshot since removed
    done = subprocess.run(
        [sys.executable, "-X", "importtime", str(REPO / "pipeline" / "curve.py"), "--arch", "agnn", "--params",
         "params.yaml", "--scenarios", "test.parquet", "--models", "models/agnn", "--out", "curve.json"],
        cwd=tmp_path, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(REPO / "src")})  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "no snapshots in models/agnn" in done.stdout and (tmp_path / "curve.json").read_text() == "{}\n"
    assert not re.search(r"\| torch$", done.stderr, re.MULTILINE)  # -X importtime: a line per module imported
