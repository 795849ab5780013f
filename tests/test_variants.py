"""multinav variant: a run's params and metrics kept in reports/variants/, seen by the real `dvc metrics show`."""

import json
import shutil
import subprocess
import sys

import pytest
import yaml

from multinav.cli import main
from multinav.reporting.variants import committed_scale, register, save_variant

ROWS = {
    "v1_o0": {"success_to_goal": 1.0, "collision_rate": None, "step_efficiency": None, "all_success_share": 1.0},
    "v3_o1": {"success_to_goal": 0.5, "collision_rate": 0.02, "step_efficiency": 0.9, "all_success_share": 0.25},
    "v4_o0": {"success_to_goal": 0.2, "collision_rate": 0.04, "step_efficiency": 0.7, "all_success_share": 0.0},
}


@pytest.fixture
def run(tmp_path, repo_root):
    """A repository root with the real dvc.yaml and a finished run's params and metrics."""
    shutil.copy(repo_root / "dvc.yaml", tmp_path / "dvc.yaml")
    (tmp_path / "run" / "metrics").mkdir(parents=True)
    (tmp_path / "run" / "params.yaml").write_text("train:\n  seed: 3\n")
    (tmp_path / "run" / "metrics" / "agnn.json").write_text(json.dumps(ROWS))
    (tmp_path / "run" / "metrics" / "runtime.json").write_text(json.dumps({"agnn": {"ms": 1.0}}))
    (tmp_path / "run" / "metrics" / "label_timing.json").write_text(json.dumps({"ms_per_step": 3.0}))
    return tmp_path


def test_a_variant_keeps_params_metrics_and_the_means_over_the_rows(run):
    (run / "run" / "imitation.json").write_text(json.dumps({"losses": {"agnn": 0.16}}))
    out = save_variant("edge_geometry", run / "run" / "params.yaml", run / "run" / "metrics", root=run,
                       imitation=run / "run" / "imitation.json")  # fmt: skip
    assert json.loads((out / "imitation.json").read_text()) == {"losses": {"agnn": 0.16}}
    assert (out / "params.yaml").read_text() == "train:\n  seed: 3\n"
    assert sorted(p.name for p in (out / "metrics").iterdir()) == ["agnn.json"]  # runtime and timing left out
    assert json.loads((out / "metrics" / "agnn.json").read_text()) == ROWS
    summary = json.loads((out / "summary" / "agnn.json").read_text())
    assert summary["success"] == pytest.approx((1.0 + 0.5 + 0.2) / 3)
    assert summary["success_3plus"] == pytest.approx((0.5 + 0.2) / 2)
    assert summary["collisions_per_m"] == pytest.approx(0.03)  # the row without a rate is left out
    assert summary["rows"] == 3
    listed = yaml.safe_load((run / "dvc.yaml").read_text())
    assert listed["metrics"].count("reports/variants/edge_geometry/summary") == 1
    assert set(listed["stages"]) >= {"train", "evaluate", "report"}  # the stages are untouched

    save_variant("edge_geometry", run / "run" / "params.yaml", run / "run" / "metrics", root=run)  # again
    save_variant("mined", run / "run" / "params.yaml", run / "run" / "metrics", root=run)
    listed = yaml.safe_load((run / "dvc.yaml").read_text())["metrics"]
    assert listed[-2:] == ["reports/variants/edge_geometry/summary", "reports/variants/mined/summary"]
    assert listed.count("reports/variants/edge_geometry/summary") == 1  # listed once, saved twice


def test_a_variant_keeps_the_scale_grid_it_ran_and_the_report_names_its_column(run):
    from multinav.reporting.document import _gate_note
    from multinav.reporting.tables import scale_table

    row = {"success_to_goal": 0.9, "all_success_share": 0.4, "collision_rate": 0.001, "start_half_width": 25.0,
           "max_steps": 300, "radius": 10.0}  # fmt: skip
    scale = run / "run" / "metrics" / "scale"
    scale.mkdir()
    (scale / "agnn.json").write_text(json.dumps({"fixed": {"v20_o0": row}}))
    (scale / "agnn_filtered.json").write_text("{}")  # the stage's file of a filter left off
    out = save_variant("edge_geometry", run / "run" / "params.yaml", run / "run" / "metrics", root=run)
    assert sorted(p.name for p in (out / "metrics" / "scale").iterdir()) == ["agnn.json"]
    found = committed_scale(run / "reports" / "variants")
    assert found == {"edge_geometry/agnn": {"fixed": {"v20_o0": row}}}
    dense = {"fixed": {"v20_o0": {**row, "radius": None}}}
    table = scale_table({"original": dense, **found}, {})
    assert "A-GNN (`edge_geometry`): success / all / coll. per m" in table.splitlines()[0]
    assert "| fixed | 20 | 0 | 50 m, 300 | 0.900 / 0.400 / 1.00e-03 | 0.900 / 0.400 / 1.00e-03 |" in table
    note = _gate_note({"original": dense, **found})
    assert note == " Graphs gated by distance (`scale.radius`): A-GNN (`edge_geometry`) at 10 m; the others dense."
    (scale / "agnn.json").write_text(json.dumps({"v20_o0": row}))  # a per-combination file in the wrong place
    with pytest.raises(ValueError, match="agnn.json: not a scale grid's metrics"):
        save_variant("broken", run / "run" / "params.yaml", run / "run" / "metrics", root=run)
    assert not (run / "reports" / "variants" / "broken").exists()


def test_a_variant_keeps_the_training_curve_the_curve_stage_wrote(run):
    curve = run / "run" / "metrics" / "curve"
    curve.mkdir()
    entry = {"epoch": 10, "sample_passes": 2_000_000, "success": 0.4, "success_3plus": 0.3, "val_loss": 0.25}
    (curve / "agnn.json").write_text(json.dumps({"epoch_010": entry}))
    (curve / "gain.json").write_text("{}")  # a training without snapshots
    out = save_variant("long", run / "run" / "params.yaml", run / "run" / "metrics", root=run)
    assert sorted(p.name for p in (out / "metrics" / "curve").iterdir()) == ["agnn.json"]
    assert json.loads((out / "metrics" / "curve" / "agnn.json").read_text()) == {"epoch_010": entry}
    assert sorted(p.name for p in (out / "summary").iterdir()) == ["agnn.json"]  # a curve is no controller
    (curve / "agnn.json").write_text(json.dumps({"epoch_010": {"success": 0.4}}))
    with pytest.raises(ValueError, match="agnn.json: not a training curve"):
        save_variant("broken", run / "run" / "params.yaml", run / "run" / "metrics", root=run)
    assert not (run / "reports" / "variants" / "broken").exists()


def test_dvc_metrics_show_lists_the_variant_beside_the_main_run(run, repo_root):
    save_variant("edge_geometry", run / "run" / "params.yaml", run / "run" / "metrics", root=run)
    shutil.copy(repo_root / "params.yaml", run / "params.yaml")  # dvc.yaml's train stages come from it
    subprocess.run([sys.executable, "-m", "dvc", "init", "--no-scm", "-q"], cwd=run, check=True)
    shown = subprocess.run([sys.executable, "-m", "dvc", "metrics", "show", "--json"], cwd=run,
                           capture_output=True, text=True, check=True)  # fmt: skip
    (workspace,) = json.loads(shown.stdout).values()
    data = workspace["data"]["reports/variants/edge_geometry/summary/agnn.json"]["data"]
    assert data["success"] == pytest.approx(1.7 / 3)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["Edge-Geometry"], "lower-case letters"),
        (["ok", "--params", "absent.yaml"], "absent.yaml: no such params file"),
        (["ok", "--params", "run/params.yaml", "--metrics", "run/params.yaml"], "no per-combination metrics"),
        (["ok", "--params", "run/params.yaml", "--metrics", "run/metrics", "--imitation", "run/metrics/agnn.json"],
         "not the report's imitation.json"),
    ],
)
def test_bad_input_is_named_and_nothing_is_written(run, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(run)
    before = (run / "dvc.yaml").read_text()
    assert main(["variant", *argv]) == 2
    assert message in capsys.readouterr().err
    assert not (run / "reports").exists()
    assert (run / "dvc.yaml").read_text() == before


def test_a_metrics_list_that_is_not_last_is_refused(tmp_path):
    dvc_yaml = tmp_path / "dvc.yaml"
    dvc_yaml.write_text("metrics:\n  - a/summary\nstages:\n  s:\n    cmd: echo\n")
    with pytest.raises(ValueError, match="must come last"):
        register(dvc_yaml, "b/summary")
    assert register(dvc_yaml, "a/summary") is False  # listed already: nothing to do


def test_the_readme_is_generated_from_the_variant_files_and_names_the_experiment_that_reruns_it(run):
    train = "train:\n  lr: 0.01\n  max_epochs: 25\n"
    (run / "base.yaml").write_text(f"profile: medium\n{train}  seed: 0\nexpert:\n  solver: slsqp_fd\n")
    (run / "run" / "params.yaml").write_text(f"profile: x\n{train}  seed: 3\nexpert:\n  solver: policy\n")
    (run / "run" / "aids.yaml").write_text("train:\n  seed: 4\n")
    out = save_variant("teacher", run / "run" / "params.yaml", run / "run" / "metrics", root=run,
                       alternates={"aids": run / "run" / "aids.yaml"}, baseline=run / "base.yaml")  # fmt: skip
    text = (out / "README.md").read_text()
    assert "| `train.seed` | `3` | `0` |" in text and "| `expert.solver` | `\"policy\"` | `\"slsqp_fd\"` |" in text
    assert "`dvc exp run -S 'expert.solver=\"policy\"' -S 'train.seed=3'`" in text
    assert "profile" not in text.split("committed run's")[1] and "train.lr" not in text  # unchanged keys
    assert "| agnn | 3 | 0.567 | 0.350 | 0.417 | 3.00e-02 |" in text  # summary/agnn.json, rounded
    assert "`params_aids.yaml`" in text and (out / "params_aids.yaml").read_text() == "train:\n  seed: 4\n"
    first = text
    save_variant("teacher", out / "params.yaml", out / "metrics", root=run,
                 alternates={"aids": out / "params_aids.yaml"}, baseline=run / "base.yaml")  # from its own files
    assert (out / "README.md").read_text() == first
    with pytest.raises(ValueError, match="an alternate is a lower-case label and a params file"):
        save_variant("teacher", out / "params.yaml", out / "metrics", root=run, alternates={"aids": run / "nope"})


def test_a_variants_readme_lists_the_keys_that_change_results_and_no_worker_count(run):
    (run / "baseline.yaml").write_text("train:\n  seed: 0\nevaluate:\n  n_jobs: -1\n  max_steps: 200\n")
    (run / "run" / "params.yaml").write_text("train:\n  seed: 3\nevaluate:\n  n_jobs: 1\n  max_steps: 200\n")
    out = save_variant("seeded", run / "run" / "params.yaml", run / "run" / "metrics", root=run,
                       baseline=run / "baseline.yaml")  # fmt: skip
    readme = (out / "README.md").read_text()
    assert "| `train.seed` | `3` | `0` |" in readme
    assert "Rerun as a DVC experiment: `dvc exp run -S 'train.seed=3'`." in readme  # n_jobs changes no result
    assert "n_jobs" not in readme and "max_steps" not in readme


def test_a_combination_the_variant_dropped_is_removed_by_its_rerun_command(run):
    import re
    import shlex

    from dvc.utils.hydra import apply_overrides

    base = {"sample": {"train": {"v1_o0": 100, "v2_o0": 200, "v3_o0": 300}}, "train": {"seed": 0}}
    mine = {"sample": {"train": {"v1_o0": 300}}, "train": {"seed": 0}}
    (run / "base.yaml").write_text(yaml.safe_dump(base))
    (run / "run" / "params.yaml").write_text(yaml.safe_dump(mine))
    out = save_variant("alone", run / "run" / "params.yaml", run / "run" / "metrics", root=run,
                       baseline=run / "base.yaml")  # fmt: skip
    readme = (out / "README.md").read_text()
    assert "| `sample.train.v2_o0` | removed | `200` |" in readme
    assert "| `sample.train.v1_o0` | `300` | `100` |" in readme
    command = re.search(r"Rerun as a DVC experiment: `dvc exp run (.*)`\.", readme).group(1)
    overrides = shlex.split(command)[1::2]
    assert overrides == ["sample.train.v1_o0=300", "~sample.train.v2_o0", "~sample.train.v3_o0"]
    replay = run / "replay.yaml"
    shutil.copy(run / "base.yaml", replay)
    apply_overrides(str(replay), overrides)  # dvc's own parser of `dvc exp run -S`
    assert yaml.safe_load(replay.read_text()) == mine


def test_the_training_record_comes_from_the_store_of_the_repository_that_trained(tmp_path, monkeypatch, capsys):
    import mlflow

    from multinav.models.checkpoint import save_checkpoint
    from multinav.models.registry import build_model
    from multinav.params import ModelParams
    from multinav.reporting.variants import training_budget
    from multinav.training.resume import write_run_id

    worktree = tmp_path / "worktree"  # an experiment's checkout, with its own MLflow store
    (worktree / "data" / "models" / "mlp").mkdir(parents=True)
    (worktree / "dvc.yaml").write_text("stages: {}\n")
    client = mlflow.MlflowClient(tracking_uri=f"sqlite:///{worktree / 'mlflow.db'}")  # no global mlflow state
    run = client.create_run(client.create_experiment("train"))
    client.log_param(run.info.run_id, "data.samples_train", 1000)
    client.set_terminated(run.info.run_id)
    params = ModelParams(hidden=8, blocks=1, latent=None, norm="batch")
    folder = worktree / "data" / "models" / "mlp"
    save_checkpoint(folder / "last.pt", build_model("mlp", params), architecture="mlp", params=params,
                    extra={"epoch": 7, "best_epoch": 5, "best_val_loss": 0.25})  # fmt: skip
    write_run_id(folder, run.info.run_id)

    here = tmp_path / "here"  # where `multinav variant` runs: its own, empty store
    here.mkdir()
    (here / "dvc.yaml").write_text("stages: {}\n")
    monkeypatch.chdir(here)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    row = training_budget(worktree / "data" / "models")["architectures"]["mlp"]
    assert (row["epochs"], row["samples_train"], row["sample_passes"]) == (7, 1000, 7000)
    assert row["mlflow_run_id"] == run.info.run_id and row["seconds"] >= 0

    write_run_id(folder, "0" * 32)  # a run no store holds: said, and the record keeps what it has
    row = training_budget(worktree / "data" / "models")["architectures"]["mlp"]
    assert "sample_passes" not in row and row["epochs"] == 7
    assert f"mlp: no MLflow run {'0' * 32} in sqlite:///" in capsys.readouterr().err
