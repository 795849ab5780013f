"""Each class of bad input gives its own clear error naming the key path."""

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from default_params import default_params_raw

from multinav.params import ConfigError, load_params, parse_params
from multinav.world.combinations import combination_key

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def raw(tmp_path):
    return default_params_raw(tmp_path)


def _error(raw) -> str:
    with pytest.raises(ConfigError) as info:
        parse_params(raw, "params.yaml")
    return str(info.value)


def test_repository_params_are_valid(repo_root):
    params = load_params(repo_root / "params.yaml")
    assert params.world.dt == 0.2
    assert len(params.sample.train) == 11 and len(params.sample.test) == 25


def test_unknown_top_level_block(raw):
    raw["smaple"] = {}
    assert "smaple: unknown key" in _error(raw)


def test_misspelt_nested_key(raw):
    raw["expert"]["weights"]["obstacel"] = 3.0
    assert "expert.weights.obstacel: unknown key" in _error(raw)


def test_wrong_type(raw):
    raw["expert"]["horizon"] = "twenty"
    assert "expert.horizon:" in _error(raw)


def test_no_silent_coercion(raw):
    bad = copy.deepcopy(raw)
    bad["sample"]["collision_mode"] = 1
    assert "sample.collision_mode:" in _error(bad)
    bad = copy.deepcopy(raw)
    bad["label"]["steps"] = 12.5
    assert "label.steps:" in _error(bad)


def test_negative_count(raw):
    raw["sample"]["train"]["v1_o0"] = -3
    assert "sample.train: v1_o0: a scenario count must be a positive integer, got -3" in _error(raw)
    raw["sample"]["train"] = [{"vehicles": 1, "obstacles": 0, "scenarios": -3}]  # the list form
    assert "sample.train.0.scenarios: Input should be greater than 0" in _error(raw)


def test_a_grid_key_that_names_no_combination(raw):
    raw["sample"]["test"]["v1-o0"] = 5
    assert "sample.test: 'v1-o0' is not a combination key v{vehicles}_o{obstacles}" in _error(raw)


def test_zero_horizon(raw):
    raw["expert"]["horizon"] = 0
    assert "expert.horizon: Input should be greater than 0" in _error(raw)


def test_inverted_bounds(raw):
    raw["sample"]["layout"] = {"obstacle_radius": {"low": 3.0, "high": 1.0}}
    expected = "sample.layout.obstacle_radius: range: lower bound 3.0 must be below upper bound 1.0"
    assert expected in _error(raw)
    bad = copy.deepcopy(raw)
    del bad["sample"]["layout"]
    bad["expert"]["control_lower"] = [1.0, -0.8]
    bad["expert"]["control_upper"] = [-1.0, 0.8]
    assert "expert: pedal bounds: lower bound 1.0 must be below upper bound -1.0" in _error(bad)


def test_unknown_name(raw):
    raw["expert"]["solver"] = "newton"
    msg = _error(raw)
    assert "expert.solver:" in msg and "'slsqp'" in msg and "'ipopt'" in msg


def test_duplicate_combination(raw, tmp_path):
    path = tmp_path / "params.yaml"
    text = yaml.safe_dump(raw, sort_keys=False)
    path.write_text(text.replace("  test:\n", "  test:\n    v1_o0: 7\n", 1))
    with pytest.raises(ConfigError, match=r"line \d+: key 'v1_o0' given twice in one mapping"):
        load_params(path)
    raw["sample"]["test"] = [{"vehicles": 1, "obstacles": 0, "scenarios": 2}] * 2  # the list form
    assert "sample: test: combination listed twice: v1_o0" in _error(raw)


def test_several_errors_reported_together(raw):
    raw["expert"]["horizon"] = -1
    raw["label"]["stepz"] = 3
    msg = _error(raw)
    assert "expert.horizon" in msg and "label.stepz: unknown key" in msg


def test_missing_file_and_non_mapping(tmp_path):
    with pytest.raises(ConfigError, match="no such parameter file"):
        load_params(tmp_path / "nope.yaml")
    (tmp_path / "p.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_params(tmp_path / "p.yaml")


@pytest.mark.parametrize("path, value", [
    (("train", "lr"), float("nan")),
    (("label", "noise", "sigma"), [0.25, float("nan"), 0.1, 0.25]),
    (("world", "dt"), float("inf")),
    (("expert", "weights", "distance"), float("-inf")),
])
def test_float_params_refuse_nan_and_infinities(tmp_path, path, value):
    raw = default_params_raw(tmp_path)
    node = raw
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    params_path = tmp_path / "params.yaml"
    params_path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=rf"{'.'.join(path)}.*finite number"):
        load_params(params_path)


STAGE_ARGS = {
    "sample": ["--out", "out"],
    "label": ["--scenarios", "missing.parquet", "--out", "out"],
    "train": ["--arch", "agnn", "--out", "out"],
    "evaluate": ["--arch", "pursuit", "--model", "m", "--out", "out", "--metrics", "m.json"],
    "runtime": ["--scenarios", "missing.parquet", "--models", "m", "--out", "r.json"],
    "report": ["--metrics", "m", "--eval", "e", "--models", "m", "--labels", "l", "--out", "out"],
}


@pytest.mark.parametrize("stage", sorted(STAGE_ARGS))
def test_every_stage_entry_reports_bad_params_in_plain_words_and_exit_code_2(tmp_path, stage):
    raw = default_params_raw(tmp_path)
    raw["train"]["lr"] = float("nan")
    raw["label"]["steps_per_trajectory"] = 3
    params_path = tmp_path / "params.yaml"
    params_path.write_text(yaml.safe_dump(raw))
    result = subprocess.run(
        [sys.executable, str(REPO / "pipeline" / f"{stage}.py"), "--params", str(params_path), *STAGE_ARGS[stage]],
        capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith(f"{stage}: ") and "Traceback" not in result.stderr
    assert "train.lr" in result.stderr and "finite number" in result.stderr
    assert "label.steps_per_trajectory: unknown key" in result.stderr
    assert not (tmp_path / "out").exists()


def test_vehicle_capacity_is_the_jamming_count_of_the_smaller_window():
    from multinav.params import LayoutParams

    # starts: 0.547 (2*15 + 5)^2 / (pi 5^2 / 4) = 34.1; targets: 0.547 (2*20 + 5)^2 / 5^2 = 44.3
    assert LayoutParams().vehicle_capacity() == 34
    # a wide start square leaves the target disc as the limit
    assert LayoutParams(start_half_width=100.0).vehicle_capacity() == 44


def test_a_crowd_the_layout_cannot_hold_fails_at_once_naming_combination_and_limit(raw):
    raw["sample"]["test"]["v1000_o0"] = 2
    msg = _error(raw)
    assert "sample: test: v1000_o0: at most 34 vehicles fit the layout" in msg


def test_the_independent_sampler_has_no_crowd_limit(raw):
    raw["sample"]["collision_mode"] = False
    raw["sample"]["test"]["v40_o0"] = 2
    parse_params(raw)


@pytest.mark.parametrize("key, value, message", [
    (("evaluate", "combinations"), ["v1_o0", "v9_o9"], "evaluate.combinations: v9_o9 not in sample.test"),
    (("report", "figure_combination"), "v9_o9", "report.figure_combination: v9_o9 is not evaluated"),
    (("report", "attention_index"), 10, "report.attention_index: 10, but v3_o2 has 10 evaluated scenarios"),
    (("evaluate", "scenarios_per_combination"), 11, "evaluate.scenarios_per_combination: 11, more than sample.test "
                                                     "holds of v1_o0 (10), v1_o1 (10)"),
    (("runtime", "scenarios_per_combination"), 12, "runtime.scenarios_per_combination: 12, more than sample.test "
                                                    "holds of v1_o0 (10), v1_o1 (10)"),
])
def test_references_between_blocks_must_resolve(raw, key, value, message):
    raw["sample"]["test"]["v3_o2"] = 10  # not the default profile's count: a count of the test's own
    raw[key[0]][key[1]] = value
    assert message in _error(raw)


def test_the_figure_combination_must_be_among_the_evaluated_ones(raw):
    raw["evaluate"]["combinations"] = ["v1_o0"]
    assert "report.figure_combination: v6_o2 is not evaluated (v1_o0)" in _error(raw)


def test_every_mistake_across_blocks_is_named_at_once(raw):
    raw["evaluate"]["combinations"] = ["v1_o0", "v9_o9"]
    raw["report"]["attention_combination"] = "v2_o0"
    raw["scale"]["fixed"]["combinations"] = ["v500_o0", "v600_o0"]
    raw["mine"] = {"combinations": ["v500_o0"], "arena": "fixed"}
    raw["architectures"] = {"gain": {"edge_geometry": True}}
    lines = _error(raw).splitlines()[1:]
    assert [line.split(":")[0].strip() for line in lines] == [
        "evaluate.combinations", "report.figure_combination", "report.attention_combination",
        "scale.fixed.combinations", "scale.fixed.combinations", "mine.combinations", "architectures.gain.edge_geometry",
    ], lines  # fmt: skip


def test_validate_command_prints_every_error_and_stamps_only_valid_params(tmp_path):
    raw = default_params_raw(tmp_path)
    params_path, stamp = tmp_path / "params.yaml", tmp_path / "data" / "params.valid"
    params_path.write_text(yaml.safe_dump(raw))
    run = [sys.executable, "-m", "multinav", "validate", "--params", str(params_path), "--stamp", str(stamp)]
    ok = subprocess.run(run, capture_output=True, text=True)
    assert ok.returncode == 0 and "valid (profile" in ok.stdout, ok.stderr
    first = stamp.read_bytes()
    stamp.unlink()
    raw["train"]["lr"], raw["label"]["stepz"] = float("nan"), 3
    params_path.write_text(yaml.safe_dump(raw))
    bad = subprocess.run(run, capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "train.lr" in bad.stderr and "label.stepz: unknown key" in bad.stderr
    assert not stamp.exists()
    raw["train"]["lr"], raw["label"] = 0.01, {**raw["label"], "steps": 7}
    del raw["label"]["stepz"]
    params_path.write_text(yaml.safe_dump(raw))
    assert subprocess.run(run, capture_output=True).returncode == 0
    assert stamp.read_bytes() == first  # a params change alone changes nothing downstream sees


def _leaf_paths(tree, path=""):
    if isinstance(tree, list) and path.startswith("sample.t"):  # a grid, resolved: its combinations
        return {f"{path}.{combination_key(c['vehicles'], c['obstacles'])}" for c in tree}
    if not isinstance(tree, dict):
        return {path}
    return set().union(*(_leaf_paths(v, f"{path}.{k}" if path else k) for k, v in tree.items()))


@pytest.mark.parametrize("key", ["train.augment", "sample.layout.repair_after", "label.noise.sigma", "world.dt"])
def test_the_pipeline_refuses_a_key_left_to_its_default_naming_it_and_the_default(tmp_path, key, capsys):
    """DVC sees only the values params.yaml states: a default that changed in the code would not
    rerun a stage, so `validate` and every stage entry refuse an unstated key before any work."""
    from multinav.cli import main
    from multinav.params import load_stage_params

    raw = default_params_raw(tmp_path)
    *parents, leaf = key.split(".")
    block = raw
    for part in parents:
        block = block[part]
    default = block.pop(leaf)
    path, stamp = tmp_path / "params.yaml", tmp_path / "params.valid"
    path.write_text(yaml.safe_dump(raw))
    assert load_params(path) is not None  # the library itself still fills defaults
    assert main(["validate", "--params", str(path), "--stamp", str(stamp)]) == 2 and not stamp.exists()
    message = capsys.readouterr().err
    assert f"{key}: not stated (default {json.dumps(default)})" in message, message
    with pytest.raises(SystemExit):
        load_stage_params(path, "train", arch="agnn")


def test_per_architecture_overrides_may_state_only_what_they_change(tmp_path):
    raw = default_params_raw(tmp_path)
    raw["architectures"]["gain"] = {"hidden": 64}
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw))
    assert load_params(path, complete=True).model_for("gain").hidden == 64


@pytest.mark.parametrize("profile", ["default", "medium", "paper"])
def test_params_yaml_states_every_key_at_every_profile(repo_root, tmp_path, profile):
    """Brute force against the schema: every leaf of the resolved params (overrides aside) is a
    leaf that the file itself writes out, whichever profile was applied last."""
    from multinav.profiles import apply_profile

    path = tmp_path / "params.yaml"
    path.write_text((repo_root / "params.yaml").read_text())
    apply_profile(profile, path, repo_root / "profiles")
    raw = yaml.safe_load(path.read_text())
    resolved = load_params(path, complete=True).model_dump(mode="json")
    stated = _leaf_paths({k: v for k, v in raw.items() if k != "architectures"})
    assert _leaf_paths({k: v for k, v in resolved.items() if k != "architectures"}) <= stated
    assert set(resolved["architectures"]) <= set(raw["architectures"])


def test_dvc_yaml_declares_exactly_the_params_each_stage_may_read(repo_root):
    from multinav.params import STAGE_PARAMS

    stages = yaml.safe_load((repo_root / "dvc.yaml").read_text())["stages"]
    assert set(stages) == set(STAGE_PARAMS)
    for name, stage in stages.items():
        declared = (stage.get("do", stage)).get("params", [])
        arch = "${key}" if isinstance(stage.get("foreach"), str) else "${item}"  # a params map: its keys
        want = [key.format(arch=arch) for key in STAGE_PARAMS[name]]
        assert sorted(declared) == sorted(want), name


def test_a_stage_cannot_read_a_key_it_does_not_declare(tmp_path):
    from multinav.params import UndeclaredParamsError, load_stage_params

    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(default_params_raw(tmp_path)))
    train = load_stage_params(path, "train", arch="gain")
    assert train.world.pedal_max == 1.0 and train.train.lr > 0
    assert train.model_for("gain").hidden == train.model.hidden
    with pytest.raises(UndeclaredParamsError, match="reads params key world.dt"):
        _ = train.world.dt
    with pytest.raises(UndeclaredParamsError, match="world.model_dump"):
        train.world.model_dump()  # a block's method reads the whole block
    with pytest.raises(UndeclaredParamsError, match="architectures.mlp"):
        train.model_for("mlp")
    with pytest.raises(UndeclaredParamsError, match="reads params key evaluate"):
        _ = train.evaluate
    report = load_stage_params(path, "report")
    assert report.sample.train and report.expert.solver
    with pytest.raises(UndeclaredParamsError, match="sample.test"):
        _ = report.sample.test


def test_a_data_share_trains_for_the_same_optimiser_steps(tmp_path):
    from multinav.training.run import schedule_at_share

    raw = default_params_raw(tmp_path)
    raw["train"] = {**raw.get("train", {}), "max_epochs": 10, "lr_patience": 3, "early_stop": 6}

    def at(share):
        return schedule_at_share(parse_params({**raw, "train": {**raw["train"], "data_fraction": share}}).train)

    quarter = at(0.25)
    assert (quarter.data_fraction, quarter.max_epochs, quarter.lr_patience, quarter.early_stop) == (0.25, 40, 12, 24)
    whole = at(1.0)
    assert (whole.max_epochs, whole.lr_patience, whole.early_stop) == (10, 3, 6)
    assert at(0.3).max_epochs == 34  # ceil(10 / 0.3): 34 epochs of 0.3 of the data >= 10 of all of it
    with pytest.raises(ConfigError, match="data_fraction"):
        at(1.5)


@pytest.mark.parametrize("block", ["label", "mine", "evaluate"])
def test_every_worker_count_takes_a_positive_count_or_minus_one(tmp_path, block):
    import os

    from multinav.threads import worker_count

    raw = default_params_raw(tmp_path)
    for bad in (0, -2):
        broken = {**raw, block: {**raw.get(block, {}), "n_jobs": bad}}
        with pytest.raises(ConfigError, match=f"{block}.n_jobs.*positive count or -1 .every CPU., got {bad}"):
            parse_params(broken)
    assert worker_count(-1) == (os.cpu_count() or 1) and worker_count(3) == 3


@pytest.mark.parametrize("setting, threads", [(None, 1), ("2", 2)])
def test_a_stage_computes_on_omp_num_threads_threads_one_when_unset(tmp_path, setting, threads):
    """Bare `dvc repro` (no `make`) gets the single-threaded, bitwise repeatable numbers too;
    on a machine with two or more cores torch alone would take them all."""
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(default_params_raw(tmp_path)))
    code = ("import torch, threadpoolctl\nfrom multinav.params import load_stage_params\n"
            f"load_stage_params({str(path)!r}, 'train', arch='agnn')\n"
            "pools = {p['num_threads'] for p in threadpoolctl.threadpool_info()}\n"
            "print(torch.get_num_threads(), max(pools or {0}))")  # fmt: skip
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    if setting:
        env["OMP_NUM_THREADS"] = setting
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == [str(threads), str(threads)]
    if setting:
        return
    bad = subprocess.run([sys.executable, "-c", code], env={**env, "OMP_NUM_THREADS": "many"}, capture_output=True,
                         text=True)  # fmt: skip
    assert bad.returncode == 2 and "OMP_NUM_THREADS='many' is not a thread count" in bad.stderr


def test_the_controller_names_of_the_params_are_the_registry_s_and_pursuit():
    from multinav.evaluation.controllers import controller_names
    from multinav.params import CONTROLLER_NAMES

    assert sorted(CONTROLLER_NAMES) == sorted(controller_names())


def test_every_per_architecture_stage_follows_the_one_list(repo_root):
    """params/model.py's TRAINABLE_ARCHITECTURES names what the registry builds; params.yaml's
    `architectures` (one entry each, the committed run trains them all) is what every
    per-architecture stage iterates over; the closed-loop stages' reference groups hold the two
    controllers that are not trained, and nothing else lists an architecture."""
    from multinav.models.registry import TRAINABLE
    from multinav.params import CONTROLLER_NAMES, TRAINABLE_ARCHITECTURES

    stages = yaml.safe_load((repo_root / "dvc.yaml").read_text())["stages"]
    raw = yaml.safe_load((repo_root / "params.yaml").read_text())
    assert TRAINABLE == TRAINABLE_ARCHITECTURES and list(raw["architectures"]) == list(TRAINABLE)
    for name in ("mine", "train", "evaluate", "curve", "scale"):
        assert stages[name]["foreach"] == "${architectures}", name
    for name in ("evaluate_reference", "scale_reference"):
        assert set(stages[name]["foreach"]) == {"original", "pursuit"}, name
    assert set(CONTROLLER_NAMES) == {*TRAINABLE, "original", "pursuit"}
    # DVC does not template top-level plots: the loss-curve plot names each, from the same list
    (curves,) = yaml.safe_load((repo_root / "dvc.yaml").read_text())["plots"]
    assert list(curves["training loss"]["y"]) == [f"data/models/{arch}/losses.csv" for arch in raw["architectures"]]
    stage_text = (repo_root / "dvc.yaml").read_text().split("\nplots:")[0]
    text = "\n".join(line.split("#")[0] for line in stage_text.splitlines())  # examples in comments aside
    assert not [arch for arch in TRAINABLE if f"/{arch}" in text or f"{arch}:" in text]
