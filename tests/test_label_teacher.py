"""A trained controller as the label source (``expert.solver: policy``), thinned runs
(``label.keep_every``) and fine-tuning from given weights (``train.init``)."""

import subprocess
import sys

import mlflow
import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
import yaml
from default_params import default_params_raw
from synthetic_labels import synthetic_set
from test_label_stage import REPO, make_inputs

from multinav.data.labels import label_files
from multinav.expert.labeling import label_settings, run_labeling
from multinav.models.checkpoint import load_checkpoint, load_original
from multinav.models.policy import Policy
from multinav.params import parse_params
from multinav.training.run import run_training
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel


def rows(directory):
    return [row for path in label_files(directory) for row in pq.read_table(path).to_pylist()]


def released_control(row) -> np.ndarray:
    """The released checkpoint's control at a stored sample's scene, computed here, apart from the stage."""
    states, targets = np.asarray(row["states"]), np.asarray(row["targets"])
    obstacles = np.asarray(row["obstacles"]).reshape(-1, 3)
    n, m = len(states), len(obstacles)
    scene = SceneBatch(states[None], targets[None], np.ones((1, n), bool), obstacles[None], np.ones((1, m), bool))
    return released_control.policy(scene)[0]


released_control.policy = Policy(load_original())


def test_the_released_checkpoint_labels_its_own_noise_free_run(tmp_path):
    _, params, scenarios = make_inputs(tmp_path, noise={"enabled": False})
    params = params.model_copy(update={"expert": params.expert.model_copy(update={"solver": "policy"})})
    summary = run_labeling(params, scenarios, tmp_path / "labels", progress=False)
    samples = rows(tmp_path / "labels")
    assert summary["total"]["samples"] == len(samples) == 4 * 8
    model = BicycleModel.from_params(params.world)
    for row, after in zip(samples, samples[1:]):
        plan = np.asarray(row["controls"])
        assert plan.shape == (1, row["n_vehicles"], 2) and row["status"] == "converged"
        np.testing.assert_allclose(plan[0], released_control(row), atol=1e-6)  # float32 network
        if after["scenario_id"] == row["scenario_id"]:  # closed loop through its own control
            np.testing.assert_allclose(np.asarray(after["states"]), model.step(np.asarray(row["states"]), plan[0]),
                                       atol=1e-9)  # fmt: skip


def test_keep_every_keeps_every_kth_sample_of_the_same_run(tmp_path):
    _, params, scenarios = make_inputs(tmp_path)
    run_labeling(params, scenarios, tmp_path / "all", progress=False)
    thinned = params.model_copy(update={"label": params.label.model_copy(update={"keep_every": 3})})
    run_labeling(thinned, scenarios, tmp_path / "thin", progress=False)
    full, thin = rows(tmp_path / "all"), rows(tmp_path / "thin")
    expected = [row for row in full if row["step"] % 3 == 0]
    assert [r["step"] for r in thin] == [0, 3, 6] * 4
    assert [(r["scenario_id"], r["states"], r["controls"]) for r in thin] == [
        (r["scenario_id"], r["states"], r["controls"]) for r in expected]  # fmt: skip


def test_the_new_keys_leave_the_fingerprint_of_mpc_labels_alone(tmp_path):
    _, params, _ = make_inputs(tmp_path)
    other = params.model_copy(update={"expert": params.expert.model_copy(update={"policy": "data/models/agnn"})})
    assert label_settings(other) == label_settings(params)  # an MPC run keeps its shards
    teacher = params.model_copy(update={"expert": params.expert.model_copy(update={"solver": "policy"})})
    assert label_settings(teacher)["expert"]["policy"] != "original"  # the weights' sha256, not the name
    thin = params.model_copy(update={"label": params.label.model_copy(update={"keep_every": 2})})
    assert label_settings(thin) != label_settings(params)


def test_a_missing_policy_stops_the_stage_before_any_labeling(tmp_path):
    params_path, _, scenarios = make_inputs(tmp_path)
    raw = yaml.safe_load(params_path.read_text())
    raw["expert"].update(solver="policy", policy=str(tmp_path / "nowhere.pt"))
    params_path.write_text(yaml.safe_dump(raw))
    out = tmp_path / "labels"
    result = subprocess.run(
        [sys.executable, str(REPO / "pipeline/label.py"), "--params", str(params_path), "--scenarios",
         str(scenarios), "--out", str(out)], capture_output=True, text=True)  # fmt: skip
    assert result.returncode != 0 and "expert.policy" in result.stderr and "nowhere.pt" in result.stderr
    assert not list(out.glob("*.parquet"))


def weights(model) -> dict[str, torch.Tensor]:
    return {k: v for k, v in model.state_dict().items() if "running" not in k and "num_batches" not in k}


@pytest.fixture
def tuning(tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.chdir(tmp_path)
    raw = default_params_raw(tmp_path)
    raw["train"].update(max_epochs=1, batch_size=64, lr=1e-12, init="original")
    return raw


def test_fine_tuning_starts_from_the_released_weights_and_records_them(tuning, tmp_path):
    run_training("agnn", parse_params(tuning), synthetic_set(), "abc", tmp_path / "tuned", log=lambda _: None)
    tuned, meta = load_checkpoint(tmp_path / "tuned" / "best.pt")
    released = weights(load_original())
    for key, value in weights(tuned).items():  # lr 1e-12: one epoch cannot move them
        torch.testing.assert_close(value, released[key], rtol=0, atol=1e-6)
    assert meta["extra"]["init_sha256"] == (tags := mlflow.search_runs(experiment_names=["multinav-train"])
                                            .iloc[0])["tags.init_sha256"]  # fmt: skip
    assert tags["tags.init"] == "original"
    tuning["train"]["init"] = None  # from scratch: other weights, and the run starts afresh
    logged = []
    run_training("agnn", parse_params(tuning), synthetic_set(), "abc", tmp_path / "tuned", log=logged.append)
    assert any("starting afresh" in line for line in logged)
    fresh = weights(load_checkpoint(tmp_path / "tuned" / "best.pt")[0])
    assert max(float((fresh[k] - released[k]).abs().max()) for k in released) > 1e-2


def test_weights_of_another_model_are_refused_naming_the_key(tuning, tmp_path):
    with pytest.raises(SystemExit, match="train.init: original does not fit gain"):
        run_training("gain", parse_params(tuning), synthetic_set(), "abc", tmp_path / "g", log=lambda _: None)
    tuning["train"]["init"] = str(tmp_path / "missing")
    with pytest.raises(SystemExit, match="train.init: .*missing: no such checkpoint"):
        run_training("agnn", parse_params(tuning), synthetic_set(), "abc", tmp_path / "a", log=lambda _: None)
