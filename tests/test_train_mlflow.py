"""MLflow tracking of a training run, against a temporary store."""

import mlflow
import pytest
from default_params import default_params_raw
from synthetic_labels import synthetic_set

from multinav.config import parse_params
from multinav.training import tracking
from multinav.training.run import run_training


@pytest.fixture
def params(tmp_path):
    raw = default_params_raw(tmp_path)
    raw["train"] = {"max_epochs": 3, "batch_size": 32, "seed": 0}
    raw["model"] = {"hidden": 16}
    raw["architectures"] = {"gain": {"hidden": 8}}
    return parse_params(raw)


def test_run_is_tracked_with_params_metrics_artifacts(params, tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(tmp_path)  # artifacts of a sqlite store default to ./mlruns
    run_training("gain", params, synthetic_set(), "abc123", tmp_path / "model", log=lambda _: None)

    client = mlflow.MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name("multinav-train")
    (run,) = client.search_runs([experiment.experiment_id])
    assert run.data.params["arch"] == "gain"
    assert run.data.params["train.max_epochs"] == "3"
    assert run.data.params["model.hidden"] == "8"  # the per-architecture override
    assert run.data.tags["labels_sha256"] == "abc123"
    assert run.data.tags["git_commit"]
    history = client.get_metric_history(run.info.run_id, "losses/val")
    assert [m.step for m in history] == [1, 2, 3]
    assert len(client.get_metric_history(run.info.run_id, "lr")) == 3
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"loss_curve.png", "checkpoint"} <= artifacts
    assert [a.path for a in client.list_artifacts(run.info.run_id, "checkpoint")] == ["checkpoint/best.pt"]
    assert (tmp_path / "model" / "history.json").exists()


def test_long_params_become_artifacts():
    short, long = tracking.split_params({"a": {"b": 1, "grid": list(range(400))}})
    assert short == {"a.b": "1"} and long == {"a.grid": list(range(400))}
    assert tracking.flatten({"x": {"y": {"z": 2}}}) == {"x.y.z": 2}


def test_default_store_is_sqlite_in_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.chdir(tmp_path)
    assert tracking.tracking_uri() == f"sqlite:///{tmp_path / 'mlflow.db'}"


def test_data_fraction_thins_the_training_split_only(params, tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(tmp_path)
    data = synthetic_set(n_trajectories=30, steps=4)
    half = params.model_copy(update={"train": params.train.model_copy(update={"data_fraction": 0.5})})
    for name, p in (("full", params), ("half", half)):
        run_training("mlp", p, data, "abc", tmp_path / name, experiment=f"exp-{name}", log=lambda _: None)
    client = mlflow.MlflowClient(tracking_uri=uri)
    logged = {
        name: client.search_runs([client.get_experiment_by_name(f"exp-{name}").experiment_id])[0].data.params
        for name in ("full", "half")
    }
    assert logged["half"]["data.samples_val"] == logged["full"]["data.samples_val"]
    assert int(logged["full"]["data.trajectories_train"]) == 24
    assert int(logged["half"]["data.trajectories_train"]) == 12
    assert logged["half"]["train.data_fraction"] == "0.5"
