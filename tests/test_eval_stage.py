"""The controllers the evaluate stage runs, and the stage script end to end on a tiny table."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml
from default_params import default_params_raw

from multinav.data.scenario_sets import draw_split, scenarios_to_table, write_scenarios
from multinav.evaluation.controllers import load_controller
from multinav.evaluation.episodes import read_episodes
from multinav.models.checkpoint import save_checkpoint
from multinav.models.registry import build_model
from multinav.params import Combination, LayoutParams, ModelParams, WorldParams
from multinav.world.batch import SceneBatch
from multinav.world.scenarios import Scenario


def test_edge_free_variant_drives_each_vehicle_as_if_alone():
    joint, alone = load_controller("original", None, WorldParams())
    rng = np.random.default_rng(0)
    starts = np.column_stack([rng.uniform(-8, 8, (3, 2)), rng.uniform(-3, 3, 3), rng.uniform(0, 2, 3)])
    targets = np.column_stack([rng.uniform(-8, 8, (3, 2)), rng.uniform(-3, 3, 3)])
    obstacles = np.array([[0.0, 0.0, 1.5], [4.0, -3.0, 2.0]])
    scene = Scenario(starts, targets, obstacles)
    together = alone(SceneBatch.from_scenarios([scene]))[0]
    singles = SceneBatch.from_scenarios([Scenario(starts[i : i + 1], targets[i : i + 1], obstacles) for i in range(3)])
    np.testing.assert_allclose(together, joint(singles)[:, 0], atol=1e-5)
    # with the other vehicles visible the controls differ
    assert np.abs(joint(SceneBatch.from_scenarios([scene]))[0] - together).max() > 1e-3


def test_controller_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown controller"):
        load_controller("nope", None, WorldParams())
    with pytest.raises(ValueError, match="needs a checkpoint"):
        load_controller("agnn", None, WorldParams())
    path = tmp_path / "mlp" / "model.pt"
    save_checkpoint(path, build_model("mlp"), architecture="mlp", params=ModelParams())
    with pytest.raises(ValueError, match="not 'agnn'"):
        load_controller("agnn", path.parent, WorldParams())
    policy, alone = load_controller("mlp", path.parent, WorldParams())
    assert policy.vehicle_edges and not alone.vehicle_edges


def test_evaluate_stage_script(tmp_path, repo_root):
    params = default_params_raw(tmp_path)
    params["evaluate"].update(max_steps=40, batch_size=5, scenarios_per_combination=3, n_jobs=1)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    combos = [Combination(vehicles=v, obstacles=o, scenarios=4) for v, o in [(1, 1), (2, 0)]]
    rows = list(draw_split("test", combos, 0, LayoutParams()))
    write_scenarios(scenarios_to_table("test", rows), tmp_path / "test.parquet")
    env = dict(os.environ, MLFLOW_TRACKING_URI=f"sqlite:///{tmp_path / 'mlflow.db'}")
    out = subprocess.run(
        [sys.executable, str(repo_root / "pipeline" / "evaluate.py"), "--arch", "pursuit",
         "--params", str(tmp_path / "params.yaml"), "--scenarios", str(tmp_path / "test.parquet"),
         "--out", str(tmp_path / "eval"), "--metrics", str(tmp_path / "m" / "pursuit.json"),
         "--summary", str(tmp_path / "s" / "pursuit.json")],
        capture_output=True, text=True, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    metrics = json.loads((tmp_path / "m" / "pursuit.json").read_text())
    assert list(metrics) == ["v1_o1", "v2_o0"]
    for summary in metrics.values():
        assert summary["episodes"] == 3
        assert set(summary) >= {"success_to_goal", "collision_rate", "step_efficiency"}
    cli = subprocess.run(
        [sys.executable, "-m", "multinav", "evaluate", "pursuit", "--params", str(tmp_path / "params.yaml"),
         "--scenarios", str(tmp_path / "test.parquet"), "--metrics", str(tmp_path / "cli.json")],
        capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert cli.returncode == 0, cli.stderr
    assert (tmp_path / "cli.json").read_bytes() == (tmp_path / "m" / "pursuit.json").read_bytes()
    assert "v2_o0: success" in cli.stdout and "mean: success" in cli.stdout
    assert "evaluate pursuit" in cli.stderr and "6/6" in cli.stderr  # a progress bar over the episodes
    floats = [v for row in metrics.values() for v in row.values() if isinstance(v, float)]
    assert floats and all(v == float(f"{v:.6g}") for v in floats)  # stored at 6 significant digits
    assert any(v != float(f"{v:.5g}") for v in floats)  # and not fewer
    summary = json.loads((tmp_path / "s" / "pursuit.json").read_text())
    assert summary["rows"] == 2 and summary["success_3plus"] is None
    assert summary["success"] == pytest.approx(np.mean([s["success_to_goal"] for s in metrics.values()]), rel=1e-5)
    table = read_episodes(tmp_path / "eval")
    first3 = [r[0] for r in rows if int(r[0].rsplit("-", 1)[1]) < 3]
    assert sorted(table["id"].to_pylist()) == sorted(first3)

    import mlflow

    mlflow.set_tracking_uri(env["MLFLOW_TRACKING_URI"])
    runs = mlflow.search_runs(experiment_names=["evaluate"])
    assert len(runs) == 1 and runs["tags.arch"][0] == "pursuit"
    assert runs["tags.checkpoint_sha256"][0] == "none" and runs["tags.labels_sha256"][0] == "none"
    assert runs["metrics.eval/v2_o0/success_to_goal"][0] == metrics["v2_o0"]["success_to_goal"]


def test_evaluate_stage_rejects_bad_requests_before_work(tmp_path, repo_root):
    params = default_params_raw(tmp_path)
    params["evaluate"] = {"combinations": ["v9_o9"]}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    rows = draw_split("test", [Combination(vehicles=1, obstacles=0, scenarios=2)], 0, LayoutParams())
    write_scenarios(scenarios_to_table("test", rows), tmp_path / "test.parquet")
    out = subprocess.run(
        [sys.executable, str(repo_root / "pipeline" / "evaluate.py"), "--arch", "pursuit",
         "--params", str(tmp_path / "params.yaml"), "--scenarios", str(tmp_path / "test.parquet"),
         "--out", str(tmp_path / "eval"), "--metrics", str(tmp_path / "m.json"), "--no-mlflow"],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode != 0 and "v9_o9" in out.stderr
    assert not (tmp_path / "eval").exists()


def test_an_evaluation_records_the_weights_and_labels_it_ran(tmp_path):
    import hashlib

    from multinav.evaluation.controllers import provenance
    from multinav.models.checkpoint import original_path
    from multinav.models.registry import build_model
    from multinav.params import ModelParams
    from multinav.training.resume import save_training_checkpoint

    save_training_checkpoint(tmp_path / "best.pt", build_model("mlp", ModelParams(hidden=8)), "mlp",
                             ModelParams(hidden=8), {"data_hash": "labels-abc"})  # fmt: skip
    trained = provenance("mlp", tmp_path)
    assert trained == {"checkpoint_sha256": hashlib.sha256((tmp_path / "best.pt").read_bytes()).hexdigest(),
                       "labels_sha256": "labels-abc"}  # fmt: skip
    released = provenance("original", None)["checkpoint_sha256"]
    assert released == hashlib.sha256(original_path().read_bytes()).hexdigest()
    assert provenance("pursuit", None) == {"checkpoint_sha256": "none", "labels_sha256": "none"}


def test_multinav_evaluate_names_a_bad_request_in_one_line(tmp_path):
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(default_params_raw(tmp_path)))
    rows = draw_split("test", [Combination(vehicles=1, obstacles=0, scenarios=2)], 0, LayoutParams())
    write_scenarios(scenarios_to_table("test", rows), tmp_path / "test.parquet")
    base = [sys.executable, "-m", "multinav", "evaluate", "--params", str(tmp_path / "params.yaml"),
            "--scenarios", str(tmp_path / "test.parquet")]  # fmt: skip
    for args, words in ((["pursuit", "--combinations", "v1_o0", "v9_o9"], "v9_o9"),
                        ([str(tmp_path / "nothing.pt")], "no such checkpoint")):  # fmt: skip
        out = subprocess.run([*base, *args], capture_output=True, text=True, cwd=tmp_path)
        assert out.returncode == 2 and words in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml", "test.parquet"]


def test_the_step_efficiency_key_decides_the_one_at_a_time_rerun():
    # evaluate.step_efficiency -> evaluate_controller: on, every episode in which all vehicles succeed is
    # rerun one vehicle at a time and the ratio is reported; off, no rerun and no ratio
    from multinav.evaluation.controllers import evaluate_controller
    from multinav.params import EvaluateParams

    combos = [Combination(vehicles=2, obstacles=0, scenarios=4)]
    rows = list(draw_split("test", combos, 0, LayoutParams()))
    runs = {}
    for flag in (True, False):
        cfg = EvaluateParams(max_steps=200, batch_size=4, n_jobs=1, step_efficiency=flag)
        (runs[flag],) = evaluate_controller("original", None, cfg, WorldParams(), rows)
    on, off = runs[True], runs[False]
    reran = on.episodes["independent_steps"].is_valid().to_numpy(zero_copy_only=False)
    assert reran.any() and on.summary["step_efficiency"] is not None
    assert not off.episodes["independent_steps"].is_valid().to_numpy(zero_copy_only=False).any()
    assert off.summary["step_efficiency"] is None
    # the joint run itself is the same either way
    assert off.summary["success_to_goal"] == on.summary["success_to_goal"]
