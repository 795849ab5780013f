"""Collision mining: first contacts in closed form, the new starts, fresh scenarios, the expert's
runs from them, and the mined samples in training."""

import math
import sys

import mlflow
import numpy as np
import pytest
from default_params import default_params_raw
from synthetic_labels import synthetic_set

from multinav.data.scenario_sets import draw_split
from multinav.evaluation.closed_loop import Rollouts
from multinav.expert.rollout import ExpertPolicy
from multinav.mining import (
    first_contact_steps,
    label_starts,
    mining_max_steps,
    mining_scenarios,
    mining_starts,
    run_policy,
)
from multinav.params import ConfigError, parse_params
from multinav.training.run import run_training
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import Scenario

FP = Footprint.default()  # 2.5 m x 1 m, centred on the state's position
BOUNDS = (1.0, 0.8)  # the default world's pedal and steering limits


def _rollouts(paths, speed, targets, obstacles):
    """Episodes from poses ``paths`` (E, T + 1, N, 3) with the constant speed ``speed``."""
    paths = np.asarray(paths, float)
    e, t1, n, _ = paths.shape
    states = np.concatenate([paths, np.full((e, t1, n, 1), speed)], -1)
    obstacles = np.asarray(obstacles, float).reshape(e, -1, 3)
    scenes = SceneBatch(states[:, 0].copy(), np.asarray(targets, float), np.ones((e, n), bool), obstacles,
                        np.ones(obstacles.shape[:2], bool))  # fmt: skip
    return Rollouts(states, np.zeros((e, t1 - 1, n, 2)), np.full(e, t1 - 1), np.ones(e, bool), scenes)


def _straight(x0, dx, y, psi, t1=41):
    x = x0 + dx * np.arange(t1)
    return np.column_stack([x, np.full(t1, y), np.full(t1, psi)])


@pytest.fixture
def episodes():
    """Three 2-vehicle episodes with one disc each: a head-on meeting, a drive into the disc, and
    two cars that pass far apart and far from their disc."""
    head_on = np.stack([_straight(-10, 0.5, 0, 0), _straight(10, -0.5, 0, math.pi)], 1)
    into_disc = np.stack([_straight(0, 0.5, 0, 0), _straight(0, 0.0, 30, 0)], 1)
    apart = np.stack([_straight(0, 0.5, 0, 0), _straight(0, 0.5, 20, 0)], 1)
    targets = np.zeros((3, 2, 3))
    discs = [[[0, 50, 1]], [[10, 0, 1]], [[0, -50, 1]]]
    return _rollouts(np.stack([head_on, into_disc, apart]), 2.5, targets, discs)


def test_first_contacts_match_the_closed_form(episodes):
    # Head on: the gap 20 - t (centres 0.5 m/step each) first reaches the car length 2.5 at t = 17.5.
    # Into the disc: the nose 0.5 t + 1.25 first reaches the disc's edge at 9 at t = 15.5.
    assert first_contact_steps(episodes, FP).tolist() == [18, 16, -1]


def test_mining_starts_go_back_from_the_contact_and_keep_the_scene(episodes):
    starts = mining_starts(episodes, FP, before=5)
    assert [(e, step) for e, step, _ in starts] == [(0, 13), (1, 11)]
    scenario = starts[0][2]
    np.testing.assert_array_equal(scenario.starts, [[-3.5, 0, 0, 2.5], [3.5, 0, math.pi, 2.5]])
    np.testing.assert_array_equal(scenario.obstacles, [[0, 50, 1]])
    assert [step for _, step, _ in mining_starts(episodes, FP, before=17)] == [1, 0]  # clamped to s_0
    with pytest.raises(ValueError, match="before"):
        mining_starts(episodes, FP, before=-1)


@pytest.fixture
def params(tmp_path):
    raw = default_params_raw(tmp_path)
    raw["train"] = {"max_epochs": 2, "batch_size": 32, "seed": 0}
    raw["model"] = {"hidden": 16}
    return parse_params(raw)


def test_mining_scenarios_are_fresh_per_round_and_drawn_like_training(params):
    combos = params.sample.train
    first, second = mining_scenarios(params, 3, 0), mining_scenarios(params, 3, 1)
    assert len(first) == len(second) == 3 * len(combos)
    assert not {sid for sid, _, _ in first} & {sid for sid, _, _ in second}
    assert first[0][0] == f"mine-{combos[0].key}-000000" and second[0][0] == f"mine-{combos[0].key}-000003"
    assert [sid for sid, _, _ in mining_scenarios(params, 3, 1)] == [sid for sid, _, _ in second]
    train_seeds = {seed for _, seed, _ in draw_split("train", combos, params.sample.seed, params.sample.layout)}
    assert not train_seeds & {seed for _, seed, _ in first + second}
    with pytest.raises(ValueError, match="per_combination"):
        mining_scenarios(params, 0, 0)


def test_crowd_mining_draws_its_combinations_in_the_scale_arena(tmp_path):
    raw = default_params_raw(tmp_path)
    raw["mine"] = {"combinations": ["v10_o0", "v12_o2"], "arena": "growing"}
    params = parse_params(raw)
    rows = mining_scenarios(params, 2, 0)
    assert [sid for sid, _, _ in rows] == ["mine-v10_o0-000000", "mine-v10_o0-000001",
                                          "mine-v12_o2-000000", "mine-v12_o2-000001"]
    arena = params.scale.growing
    for _, _, scenario in rows:
        half = arena.half_width(scenario.n_vehicles)  # the starts lie in the grown square
        assert half > params.sample.layout.start_half_width
        assert np.abs(scenario.starts[:, :2]).max() <= half
    assert np.abs(rows[0][2].starts[:, :2]).max() > params.sample.layout.start_half_width
    assert mining_max_steps(params, 10) == arena.max_steps(10) != params.evaluate.max_steps
    default = parse_params(default_params_raw(tmp_path))
    assert mining_max_steps(default, 10) == default.evaluate.max_steps


def test_the_mined_labels_take_the_mining_experts_overrides(tmp_path):
    raw = default_params_raw(tmp_path)
    raw["mine"] = {"expert": {"solver": "slsqp", "scope": "local", "local": {"sweeps": 2}}}
    crowd = parse_params(raw)
    assert crowd.expert.scope == "scene" and crowd.mine_expert().scope == "local"
    assert crowd.mine_expert().local.sweeps == 2 and crowd.mine_expert().horizon == crowd.expert.horizon
    start = Scenario(starts=np.array([[0.0, 0.0, 0.0, 1.0], [8.0, 0.5, math.pi, 1.0]]),
                     targets=np.array([[12.0, 0.0, 0.0], [-4.0, 0.5, math.pi]]), obstacles=np.zeros((0, 3)))
    (traj,) = label_starts(crowd, [("s@0", start)], steps=2, n_jobs=1)
    local = ExpertPolicy.from_params(crowd.mine_expert(), crowd.world)
    np.testing.assert_array_equal(traj.controls[0], local.act(start.starts, start.targets, start.obstacles).controls)
    scene = ExpertPolicy.from_params(crowd.expert, crowd.world)
    assert not np.allclose(traj.controls[0], scene.act(start.starts, start.targets, start.obstacles).controls)


def test_bad_mining_settings_fail_at_load(tmp_path):
    raw = default_params_raw(tmp_path)
    raw["mine"] = {"expert": {"scope": "local"}}  # the scene expert's slsqp_fd cannot run locally
    with pytest.raises(ConfigError, match="mine.expert: scope local solves each vehicle's problem with slsqp"):
        parse_params(raw)
    raw["mine"] = {"combinations": ["v500_o0"], "arena": "fixed"}
    with pytest.raises(ConfigError, match="mine.combinations: v500_o0: at most .* vehicles fit the fixed arena"):
        parse_params(raw)


def test_run_policy_keeps_the_order_of_one_combination(params):
    rows = [s for _, _, s in mining_scenarios(params, 5, 0) if s.n_vehicles == 2][:5]
    cfg = params.evaluate.model_copy(update={"batch_size": 2, "max_steps": 3})
    p = params.model_copy(update={"evaluate": cfg})
    parts = run_policy(lambda batch: np.zeros((batch.size, batch.states.shape[1], 2)), rows, p)
    assert [len(r.steps) for r in parts] == [2, 2, 1]
    starts = np.concatenate([r.states[:, 0] for r in parts])
    np.testing.assert_array_equal(starts, np.stack([s.starts for s in rows]))


def test_label_starts_run_the_noise_free_expert_from_the_new_start(params):
    start = Scenario(starts=np.array([[1.0, -2.0, 0.3, 1.5]]), targets=np.array([[12.0, 4.0, 0.0]]),
                     obstacles=np.array([[6.0, 1.0, 1.0]]))  # fmt: skip
    (traj,) = label_starts(params, [("s@7", start)], steps=3, n_jobs=1)
    assert traj.scenario_id == "s@7" and traj.n_samples == 3
    np.testing.assert_array_equal(traj.states[0], start.starts)
    expert = ExpertPolicy.from_params(params.expert, params.world)
    first = expert.act(start.starts, start.targets, start.obstacles)
    np.testing.assert_allclose(traj.controls[0], first.controls, atol=1e-9)
    model = BicycleModel.from_params(params.world)
    np.testing.assert_allclose(traj.states[1], model.step(start.starts, traj.controls[0][0]), atol=1e-12)
    # on two worker processes: the same trajectories, in the order of the starts
    other = Scenario(starts=np.array([[-3.0, 5.0, -1.0, 0.5]]), targets=np.array([[-15.0, 0.0, 2.0]]),
                     obstacles=np.zeros((0, 3)))  # fmt: skip
    starts = [("s@7", start), ("t@2", other), ("s@9", start)]
    one, two = (label_starts(params, starts, steps=3, n_jobs=n) for n in (1, 2))
    assert [t.scenario_id for t in two] == ["s@7", "t@2", "s@9"]
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.controls, b.controls)


def test_extra_samples_join_the_training_split_only(params, tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.chdir(tmp_path)
    data, extra = synthetic_set(n_trajectories=30, steps=4), synthetic_set(n_trajectories=5, steps=3)
    for name, more in (("plain", None), ("mined", extra)):
        run_training("mlp", params, data, "abc", tmp_path / name, experiment=f"exp-{name}", extra=more,
                     log=lambda _: None)  # fmt: skip
    client = mlflow.MlflowClient(tracking_uri=uri)
    logged = {
        name: client.search_runs([client.get_experiment_by_name(f"exp-{name}").experiment_id])[0].data.params
        for name in ("plain", "mined")
    }
    assert logged["mined"]["data.samples_val"] == logged["plain"]["data.samples_val"]
    assert int(logged["mined"]["data.samples_train"]) == int(logged["plain"]["data.samples_train"]) + len(extra)
    assert int(logged["mined"]["data.trajectories_train"]) == int(logged["plain"]["data.trajectories_train"]) + 5
    assert logged["mined"]["data.samples_extra"] == str(len(extra))


def _mining_params(tmp_path, **mine):
    raw = default_params_raw(tmp_path)
    raw["sample"]["train"] = [{"vehicles": v, "obstacles": o, "scenarios": 4} for v, o in ((2, 0), (1, 1))]
    raw["expert"]["horizon"] = 5
    raw["train"] = {"max_epochs": 1, "batch_size": 64, "seed": 0}
    raw["model"] = {"hidden": 8}
    raw["evaluate"] = {**raw["evaluate"], "max_steps": 60}
    raw["mine"] = {"enabled": True, "architectures": ["mlp"], "rounds": 2, "scenarios_per_combination": 6,
                   "steps_before_contact": 3, "expert_steps": 4, "n_jobs": 1, **mine}  # fmt: skip
    return parse_params(raw)


def test_mine_rounds_resume_start_afresh_on_new_settings_and_feed_training(tmp_path, monkeypatch):
    import hashlib

    from multinav.mining import mine_rounds
    from multinav.training.mined import mined_samples

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.chdir(tmp_path)
    import multinav.expert.labeling as labeling
    from multinav.params import STAGE_PARAMS, StageParams

    workers, engine = [], labeling.run_joblib
    monkeypatch.setattr(labeling, "run_joblib", lambda fn, jobs, n: workers.append(n) or engine(fn, jobs, n))
    declared = tuple(key.format(arch="mlp") for key in STAGE_PARAMS["mine"])
    params = StageParams(_mining_params(tmp_path, n_jobs=2), "mine", declared)  # only what mine@mlp declares
    data, out = synthetic_set(), tmp_path / "mined"
    summary = mine_rounds("mlp", params, data, "labels", out, log=lambda _: None)
    assert [r["round"] for r in summary["rounds"]] == [1, 2]
    assert workers == [2, 2]  # mine.n_jobs: the expert's worker processes in each round
    assert (out / "r0/model/best.pt").is_file() and (out / "r1/model/best.pt").is_file()
    assert not (out / "r2/model").exists()  # the last round's model is train@mlp's to train
    for entry in summary["rounds"]:
        assert entry["episodes"] == 12 and 0 <= entry["contact_share"] <= 1
    extra, digest = mined_samples(out, seed=0, teacher="expert", bounds=BOUNDS)
    assert len(extra) == sum(r["samples"] for r in summary["rounds"]) > 0  # a one-epoch MLP does collide
    files = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.rglob("*") if p.is_file()}
    # train.teacher: original imitates the released checkpoint at the mined states too
    from multinav.models.checkpoint import load_original
    from multinav.training.imitation_set import vehicle_controls

    distilled, same = mined_samples(out, seed=0, teacher="original", bounds=BOUNDS)
    assert same == digest and np.array_equal(distilled.states, extra.states)
    released = vehicle_controls(load_original(bounds=BOUNDS), extra)[extra.vehicle_mask]
    np.testing.assert_array_equal(distilled.controls[extra.vehicle_mask], released)
    assert np.abs(released - extra.controls[extra.vehicle_mask]).mean() > 0.05  # not the expert's

    said = []  # again, on one worker: the worker count is not a setting of the rounds
    assert mine_rounds("mlp", _mining_params(tmp_path), data, "labels", out, log=said.append) == summary
    assert not any(line.startswith("mlp epoch") or "contact in" in line for line in said), said  # no work redone
    assert {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.rglob("*") if p.is_file()} == files

    changed = _mining_params(tmp_path, expert_steps=3)
    said = []
    mine_rounds("mlp", changed, data, "labels", out, log=said.append)
    assert any("starting afresh" in line for line in said)
    assert mined_samples(out, seed=0, teacher="expert", bounds=BOUNDS)[1] != digest

    off = _mining_params(tmp_path, enabled=False)
    assert mine_rounds("mlp", off, None, "", tmp_path / "off") == {"mined": False, "rounds": []}
    assert mined_samples(tmp_path / "off", seed=0, teacher="expert", bounds=BOUNDS) == (None, "")


def test_a_crowd_round_mines_the_arenas_scenes_with_the_local_expert(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    from multinav.mining import mine_rounds
    from multinav.params import STAGE_PARAMS, StageParams

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    monkeypatch.chdir(tmp_path)
    crowd = _mining_params(tmp_path, architectures=["agnn"], rounds=1, scenarios_per_combination=2,
                           expert_steps=2, combinations=["v8_o1"], arena="growing",
                           expert={"solver": "slsqp", "scope": "local"})  # fmt: skip
    declared = tuple(key.format(arch="agnn") for key in STAGE_PARAMS["mine"])
    params = StageParams(crowd, "mine", declared)
    summary = mine_rounds("agnn", params, synthetic_set(), "labels", tmp_path / "mined", log=lambda _: None)
    (entry,) = summary["rounds"]
    assert entry["episodes"] == 2 and list(entry["contact_share_by_combination"]) == ["v8_o1"]
    assert entry["trajectories"] >= 1  # a one-epoch model collides in an 8-vehicle crossing
    table = pq.read_table(tmp_path / "mined" / entry["file"]).to_pylist()
    assert {len(row["states"]) for row in table} == {8}
    first = table[0]
    expert = ExpertPolicy.from_params(crowd.mine_expert(), crowd.world)
    plan = expert.act(np.array(first["states"]), np.array(first["targets"]), np.array(first["obstacles"]))
    np.testing.assert_allclose(np.array(first["controls"]), plan.controls, atol=1e-9)


def test_each_architecture_trains_on_its_own_rounds_when_it_mines(tmp_path):
    from multinav.params import STAGE_PARAMS, StageParams
    from multinav.training.mined import mined_source

    def source(arch, **mine):
        declared = tuple(key.format(arch=arch) for key in STAGE_PARAMS["train"])
        return mined_source(StageParams(_mining_params(tmp_path, **mine), "train", declared).mine, arch)

    assert source("mlp") == "mlp" and source("gain") is None  # own rounds; gain does not mine
    assert source("mlp", enabled=False) is None
    assert source("gain", architectures=["agnn", "gain"]) == "gain"


def test_the_rounds_restart_for_other_code_or_arena_geometry_and_the_stamp_round_trips(tmp_path, monkeypatch):
    import json

    from multinav.mining import mining_settings

    params = _mining_params(tmp_path, combinations=["v10_o0"], arena="growing")
    settings = mining_settings(params, "agnn")
    assert json.loads(json.dumps(settings)) == settings  # as settings.json reads back: no restart
    half = settings["scenes"]["10 vehicles"]["layout"]["start_half_width"]
    assert half == pytest.approx(params.scale.growing.half_width(10))  # the rule's output, not its inputs
    # the test set, the evaluation's workers and its step efficiency are not the mined episodes'
    raw = default_params_raw(tmp_path)
    other = params.model_copy(update={
        "evaluate": params.evaluate.model_copy(update={"n_jobs": 1, "step_efficiency": False, "batch_size": 7,
                                                       "scenarios_per_combination": 3}),
        "sample": params.sample.model_copy(update={"test": parse_params(raw).sample.test[:1]})})  # fmt: skip
    assert mining_settings(other, "agnn") == settings
    longer = params.model_copy(update={"evaluate": params.evaluate.model_copy(update={"max_steps": 61})})
    assert mining_settings(longer, "agnn") != settings
    monkeypatch.setattr("multinav.provenance.code_fingerprint", lambda entries: "edited code")
    assert mining_settings(params, "agnn") == {**settings, "code": "edited code"}


def test_dvc_builds_a_train_and_evaluate_stage_per_listed_architecture_on_its_own_folders(tmp_path, repo_root):
    """params.yaml's `architectures` is the one list dvc.yaml's per-architecture stages follow: an
    architecture left out has no stages; the two controllers that are not trained keep theirs."""
    import shutil
    import subprocess

    import yaml
    from dvc.repo import Repo

    raw = yaml.safe_load((repo_root / "params.yaml").read_text())
    del raw["architectures"]["gain"]
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    shutil.copy(repo_root / "dvc.yaml", tmp_path / "dvc.yaml")
    subprocess.run([sys.executable, "-m", "dvc", "init", "--no-scm", "-q"], cwd=tmp_path, check=True)
    with Repo(str(tmp_path)) as repo:
        stages = {s.name: s for s in repo.index.stages}
        deps = {d.def_path for d in stages["train@mlp"].deps}
        assert "data/mined/mlp" in deps and "--mined data/mined/mlp --out data/models/mlp" in stages["train@mlp"].cmd
        assert "data/models/mlp" in {d.def_path for d in stages["evaluate@mlp"].deps}
        assert not [name for name in stages if name.endswith("@gain")]
        assert {"evaluate_reference@original", "evaluate_reference@pursuit", "scale_reference@original"} <= set(stages)
        assert "data/models" in {d.def_path for d in stages["runtime"].deps}
