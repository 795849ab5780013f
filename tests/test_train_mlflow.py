"""MLflow tracking of a training run, against a temporary store."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mlflow
import pytest
import yaml
from default_params import default_params_raw
from dvc_repo import git_dvc_repo
from synthetic_labels import synthetic_set

from multinav import tracking
from multinav.params import STAGE_PARAMS, StageParams, parse_params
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
    declared = tuple(key.format(arch="gain") for key in STAGE_PARAMS["train"])
    stage_view = StageParams(params, "train", declared)  # the training reads only what train@gain declares
    run_training("gain", stage_view, synthetic_set(), "abc123", tmp_path / "model", log=lambda _: None)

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
    rows = (tmp_path / "model" / "losses.csv").read_text().splitlines()  # dvc.yaml's plot of it
    assert rows[0] == "epoch,train,val,lr" and [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3"]
    assert [float(r.split(",")[2]) for r in rows[1:]] == pytest.approx([m.value for m in history], rel=1e-5)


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
    # the same optimiser steps: twice the epochs on half the trajectories, as logged and as run
    assert int(logged["half"]["train.max_epochs"]) == 2 * int(logged["full"]["train.max_epochs"])
    ran = {n: len(json.loads((tmp_path / n / "history.json").read_text())["val_loss"]) for n in ("full", "half")}
    assert ran["half"] == 2 * ran["full"]


def test_the_store_belongs_to_the_repository_not_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    (tmp_path / "dvc.yaml").write_text("stages: {}\n")
    inner = tmp_path / "src" / "deep"
    inner.mkdir(parents=True)
    monkeypatch.chdir(inner)
    assert tracking.tracking_uri() == f"sqlite:///{tmp_path / 'mlflow.db'}"
    # `dvc exp run --temp` and queued runs execute in copies inside the repository's .dvc/
    copy = tmp_path / ".dvc" / "tmp" / "exps" / "tmpab12cd"
    copy.mkdir(parents=True)
    (copy / "dvc.yaml").write_text("stages: {}\n")
    assert tracking.repository_root(copy) == tmp_path
    assert tracking.repository_root(copy / "pipeline") == tmp_path


LOG_RUN = """
import sys, mlflow
from multinav import tracking
tracking.open_experiment(mlflow, "probe")
with mlflow.start_run(run_name=sys.argv[1]) as run:
    mlflow.log_artifact(sys.argv[2])
print(run.info.run_id)
"""


def _log_run(checkout: Path, name: str) -> str:
    """One run logged by a fresh process working in ``checkout``, as a stage would."""
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    out = subprocess.run([sys.executable, "-c", LOG_RUN, name, "note.txt"], cwd=checkout, env=env,
                         capture_output=True, text=True, check=True)  # fmt: skip
    return out.stdout.split()[-1]


def test_a_moved_checkout_keeps_its_artifacts_in_its_own_folder(tmp_path):
    old, new = tmp_path / "old", tmp_path / "new"
    old.mkdir()
    (old / "dvc.yaml").write_text("stages: {}\n")
    (old / "note.txt").write_text("first")
    first = _log_run(old, "first")
    assert (old / "mlruns" / "probe").is_dir()
    old.rename(new)
    second = _log_run(new, "second")
    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{new / 'mlflow.db'}")
    assert client.get_experiment_by_name("probe").artifact_location == str(new / "mlruns" / "probe")
    for run_id in (first, second):
        uri = client.get_run(run_id).info.artifact_uri.removeprefix("file://")
        assert uri.startswith(str(new / "mlruns" / "probe")), uri
        assert (Path(uri) / "note.txt").read_text() == "first"


def test_no_experiment_of_the_store_points_outside_the_repository(tmp_path):
    """A store first opened in a profile's checkout (runs/default) got MLflow's Default experiment
    there; the next opening re-points it at the store's own mlruns/."""
    (tmp_path / "dvc.yaml").write_text("stages: {}\n")
    checkout = tmp_path / "runs" / "default"
    checkout.mkdir(parents=True)
    (checkout / "dvc.yaml").write_text("stages: {}\n")
    (checkout / "note.txt").write_text("first")
    _log_run(checkout, "from the checkout")
    assert not (tmp_path / "runs" / "default" / "mlflow.db").exists()  # the repository's store
    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    homes = {e.name: e.artifact_location for e in client.search_experiments(view_type=mlflow.entities.ViewType.ALL)}
    assert set(homes) == {"Default", "probe"}
    inside = str(tmp_path / "mlruns") + "/"
    assert all(home.removeprefix("file://").startswith(inside) for home in homes.values()), homes


def test_a_finished_training_resumed_opens_no_run_and_logs_nothing(params, tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(tmp_path)
    data = synthetic_set()
    run_training("gain", params, data, "abc123", tmp_path / "model", log=lambda _: None)
    client = mlflow.MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name("multinav-train").experiment_id
    (done,) = client.search_runs([experiment])
    said = []
    state = run_training("gain", params, data, "abc123", tmp_path / "model", log=said.append)
    assert state.finished and any("had finished" in line for line in said)
    (again,) = client.search_runs([experiment])
    assert again.info.run_id == done.info.run_id and again.info.end_time == done.info.end_time
    assert len(client.get_metric_history(done.info.run_id, "best/val_loss")) == 1
    assert len(client.list_artifacts(done.info.run_id, "checkpoint")) == 1


KILLED_TRAINING = """
import sys
sys.path.insert(0, {tests!r})
from default_params import default_params_raw
from pathlib import Path
from synthetic_labels import synthetic_set
from multinav.params import parse_params
from multinav.training.run import run_training
raw = default_params_raw(Path({tmp!r}))
raw["train"] = {{"max_epochs": 100000, "early_stop": 100000, "batch_size": 32, "seed": 0}}
raw["model"] = {{"hidden": 8}}
print("training", flush=True)
run_training("mlp", parse_params(raw), synthetic_set(), "abc", Path({tmp!r}) / "model", log=lambda _: None)
"""


def test_a_training_killed_by_sigterm_ends_its_mlflow_run_as_killed(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    script = KILLED_TRAINING.format(tests=str(Path(__file__).parent), tmp=str(tmp_path))
    env = {**os.environ, "MLFLOW_TRACKING_URI": uri}
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    last = tmp_path / "model" / "last.pt"
    for _ in range(1200):  # the run is open once the first epoch is checkpointed
        if last.exists() or proc.poll() is not None:
            break
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()
    proc.terminate()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    client = mlflow.MlflowClient(tracking_uri=uri)
    (run,) = client.search_runs([client.get_experiment_by_name("multinav-train").experiment_id])
    assert run.info.status == "KILLED" and run.info.end_time is not None


PROBE_STAGE = """
import mlflow, yaml
from multinav import tracking
tracking.open_experiment(mlflow, "probe")
a = yaml.safe_load(open("params.yaml"))["a"]
where = tracking.experiment_tags()
with mlflow.start_run(run_name=tracking.run_name("probe", where)):
    mlflow.set_tags(where)
    mlflow.log_param("a", a)
open("out.txt", "w").write(str(a))
"""


def test_dvc_experiments_temp_and_queued_land_in_the_repository_store(tmp_path):
    sh, dvc = git_dvc_repo(tmp_path)
    (tmp_path / "params.yaml").write_text("a: 1\n")
    (tmp_path / "probe.py").write_text(PROBE_STAGE)
    (tmp_path / "dvc.yaml").write_text(
        "stages:\n  probe:\n    cmd: python probe.py\n    deps: [probe.py]\n    params: [a]\n    outs: [out.txt]\n"
    )
    (tmp_path / ".gitignore").write_text("mlflow.db\nmlruns/\n")
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "probe")
    sh(dvc, "exp", "run", "--temp", "-S", "a=2")
    sh(dvc, "exp", "run", "--queue", "-n", "three", "-S", "a=3")
    sh(dvc, "queue", "start")
    for _ in range(240):
        if "Success" in sh(dvc, "queue", "status") or "Failed" in sh(dvc, "queue", "status"):
            break
        time.sleep(0.5)
    assert "Success" in sh(dvc, "queue", "status")
    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("probe").experiment_id])
    assert sorted(r.data.params["a"] for r in runs) == ["2", "3"]
    assert all(r.info.artifact_uri.removeprefix("file://").startswith(str(tmp_path / "mlruns")) for r in runs)
    assert not list((tmp_path / ".dvc" / "tmp").rglob("mlflow.db"))
    # each run names its experiment and the commit it started from, and is found by that name
    head = sh("git", "rev-parse", "HEAD").strip()
    (queued,) = client.search_runs([runs[0].info.experiment_id], "tags.dvc_experiment = 'three'")
    assert queued.data.params["a"] == "3" and queued.info.run_name == "probe @ three"
    assert all(r.data.tags["dvc_baseline"] == r.data.tags["git_commit"] == head for r in runs)


class NoRun:
    """An MLflow stand-in with no active run."""

    @staticmethod
    def active_run():
        return None


def test_a_sigterm_during_a_store_write_waits_until_the_write_is_done():
    # An exit raised inside a SQLite write left the database locked and the run RUNNING.
    from multinav.tracking import in_write, tracked_run_status

    store = {}
    exec(compile("import os, signal, sys, time\n"
                 "def write(log):\n    os.kill(os.getpid(), signal.SIGTERM)\n    time.sleep(0.2)\n"
                 "    log.append('written')\n    return sys._getframe()\n",
                 "/venv/site-packages/sqlalchemy/orm/fake.py", "exec"), store)  # fmt: skip

    log = []
    with pytest.raises(SystemExit) as stopped:
        with tracked_run_status(NoRun):
            frame = store["write"](log)
            log.append("after")
            time.sleep(2)  # the deferred exit lands here
    assert stopped.value.code == 143 and log == ["written", "after"]
    assert in_write(frame) and not in_write(sys._getframe())
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)  # no alarm left behind


def test_a_sigterm_during_a_checkpoint_write_exits_after_a_whole_checkpoint():
    # An exit raised inside torch.save made its zip writer fail on closing: the process ended with
    # that RuntimeError (exit 1), not 143, and the run was marked FAILED.
    import io

    import torch

    from multinav.tracking import tracked_run_status

    class KilledWhileWriting(io.BytesIO):
        def write(self, data):
            if not self.tell():
                os.kill(os.getpid(), signal.SIGTERM)
            return super().write(data)

    weights = {"w": torch.arange(100_000, dtype=torch.float32)}
    f = KilledWhileWriting()
    with pytest.raises(SystemExit) as stopped:
        with tracked_run_status(NoRun):
            torch.save(weights, f)
            time.sleep(2)  # the deferred exit lands here
    assert stopped.value.code == 143
    assert torch.equal(torch.load(io.BytesIO(f.getvalue()))["w"], weights["w"])


TAGS_STAGE = """
import json
from multinav import tracking
json.dump(tracking.experiment_tags(), open("tags.json", "w"))
"""


def test_a_workspace_repro_that_rewrites_committed_results_tags_its_commit_clean(tmp_path):
    """A profile's run (``runs/PROFILE``) commits its params and reruns stages whose committed outputs
    and ``dvc.lock`` it rewrites as it goes: a later stage still runs the commit's code, so its runs
    carry the commit without ``-dirty``; a changed tracked file that the pipeline does not write
    marks it dirty."""
    sh, dvc = git_dvc_repo(tmp_path)
    (tmp_path / "params.yaml").write_text("a: 1\n")
    (tmp_path / "tags.py").write_text(TAGS_STAGE)
    (tmp_path / "notes.txt").write_text("a tracked file no stage writes\n")
    stages = {"first": {"cmd": "python -c \"import yaml; open('result.txt', 'w').write(str(yaml.safe_load(open("
                               "'params.yaml'))['a']))\"", "params": ["a"], "outs": [{"result.txt": {"cache": False}}]},
              "probe": {"cmd": "python tags.py", "deps": ["tags.py", "result.txt"],
                        "outs": [{"tags.json": {"cache": False}}]}}  # fmt: skip
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": stages}))
    sh(dvc, "repro", "-q")
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "a run with its results")
    (tmp_path / "params.yaml").write_text("a: 2\n")
    sh("git", "commit", "-qam", "another profile")  # as multinav checkout commits a profile
    sh(dvc, "repro", "-q")
    head = sh("git", "rev-parse", "HEAD").strip()
    assert sh("git", "diff", "--name-only", "HEAD").split() == ["dvc.lock", "result.txt", "tags.json"]
    tags = json.loads((tmp_path / "tags.json").read_text())
    assert tags == {"dvc_experiment": "workspace", "dvc_baseline": head, "git_commit": head}
    (tmp_path / "notes.txt").write_text("changed\n")
    assert tracking.git_commit(tmp_path) == f"{head}-dirty"
