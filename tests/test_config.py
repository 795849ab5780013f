"""Each class of bad input gives its own clear error naming the key path."""

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from default_params import default_params_raw

from multinav.config import ConfigError, load_params, parse_params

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
    raw["sample"]["train"][0]["scenarios"] = -3
    assert "sample.train.0.scenarios: Input should be greater than 0" in _error(raw)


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


def test_duplicate_combination(raw):
    raw["sample"]["test"].append(dict(raw["sample"]["test"][0]))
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
