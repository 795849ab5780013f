import os
import shutil
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from default_params import default_params_raw

from multinav.data.scenario_sets import (
    SCENARIO_SCHEMA,
    draw_split,
    read_scenarios,
    scenario_seed,
    scenarios_to_table,
    write_scenarios,
)
from multinav.params import Combination, LayoutParams
from multinav.world.scenarios import sample_scenario

COMBOS = [Combination(vehicles=v, obstacles=o, scenarios=30) for v, o in [(1, 0), (2, 3), (4, 1)]]


def _write(tmp_path, name, split="test", combos=COMBOS):
    table = scenarios_to_table(split, draw_split(split, combos, 0, LayoutParams()))
    write_scenarios(table, tmp_path / name)
    return tmp_path / name


def test_same_seed_gives_byte_identical_parquet(tmp_path):
    a, b = _write(tmp_path, "a.parquet"), _write(tmp_path, "b.parquet")
    assert a.read_bytes() == b.read_bytes()


def test_round_trip_and_schema(tmp_path):
    path = _write(tmp_path, "t.parquet")
    assert pq.read_schema(path).equals(SCENARIO_SCHEMA, check_metadata=False)
    rows = read_scenarios(path)
    assert len(rows) == 90 and len({r[0] for r in rows}) == 90
    scenario_id, seed, scenario = rows[45]
    assert scenario_id == "test-v2_o3-000015"
    redrawn = sample_scenario(np.random.default_rng(seed), 2, 3, LayoutParams(), placement="test")
    np.testing.assert_array_equal(redrawn.starts, scenario.starts)
    np.testing.assert_array_equal(redrawn.obstacles, scenario.obstacles)


def test_larger_counts_extend_smaller_ones(tmp_path):
    small = read_scenarios(_write(tmp_path, "s.parquet"))
    big = [Combination(vehicles=c.vehicles, obstacles=c.obstacles, scenarios=60) for c in COMBOS]
    large = {r[0]: r for r in read_scenarios(_write(tmp_path, "l.parquet", combos=big))}
    for scenario_id, _, scenario in small:
        np.testing.assert_array_equal(large[scenario_id][2].targets, scenario.targets)


def test_train_and_test_streams_are_disjoint(tmp_path):
    train = read_scenarios(_write(tmp_path, "tr.parquet", split="train"))
    test = read_scenarios(_write(tmp_path, "te.parquet", split="test"))
    assert not {r[1] for r in train} & {r[1] for r in test}
    train_starts = {r[2].starts.tobytes() for r in train}
    assert not any(r[2].starts.tobytes() in train_starts for r in test)
    assert scenario_seed(0, "train", 2, 3, 5) != scenario_seed(0, "test", 2, 3, 5)


def test_reader_rejects_other_tables(tmp_path):
    import pyarrow as pa

    pq.write_table(pa.table({"x": [1]}), tmp_path / "x.parquet")
    with pytest.raises(ValueError, match="not a scenario table"):
        read_scenarios(tmp_path / "x.parquet")


def _run_stage(repo_root, params, out, cwd=None):
    env = {**os.environ, "PYTHONPATH": str(repo_root / "src")}
    return subprocess.run(
        [sys.executable, str(repo_root / "pipeline/sample.py"), "--params", str(params), "--out", str(out)],
        capture_output=True, text=True, env=env, cwd=cwd,
    )


def test_stage_rejects_bad_params_before_writing(repo_root, tmp_path):
    raw = default_params_raw(tmp_path)
    raw["sample"]["test"]["v1_o0"] = 0
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    result = _run_stage(repo_root, tmp_path / "params.yaml", tmp_path / "out")
    assert result.returncode != 0
    assert "sample.test: v1_o0: a scenario count must be a positive integer, got 0" in result.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_dvc_repro_sample_on_a_fresh_clone(repo_root, tmp_path):
    if not (repo_root / ".git").exists():
        pytest.skip("not a git checkout")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(repo_root), str(clone)], check=True)
    bin_dir = os.path.dirname(sys.executable)
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}"}
    dvc = shutil.which("dvc", path=env["PATH"])
    from multinav.profiles import apply_profile

    apply_profile("default", clone / "params.yaml", clone / "profiles")  # the tiny embedded default
    raw = yaml.safe_load((clone / "params.yaml").read_text())
    raw["sample"]["layout"]["widening_batch"] = 200  # a small reference batch: the draws are tested elsewhere
    (clone / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    result = subprocess.run([dvc, "repro", "sample"], cwd=clone, env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr + result.stdout
    train = read_scenarios(clone / "data/scenarios/train.parquet")
    test = read_scenarios(clone / "data/scenarios/test.parquet")
    params = yaml.safe_load((clone / "params.yaml").read_text())["sample"]
    assert len(train) == sum(params["train"].values())  # the grids: {v{N}_o{M}: count}
    assert len(test) == sum(params["test"].values())
    assert (clone / "dvc.lock").exists()
    # bytecode that later stages write into hashed source folders changes nothing DVC sees
    cache = clone / "src/multinav/expert/__pycache__"
    cache.mkdir(exist_ok=True)
    (cache / "cost.cpython-311.pyc").write_bytes(b"\x00bytecode")
    ignored = subprocess.run([dvc, "check-ignore", str(cache / "cost.cpython-311.pyc")], cwd=clone, env=env,
                             capture_output=True, text=True)  # fmt: skip
    assert ignored.returncode == 0, ignored.stdout + ignored.stderr
    again = subprocess.run([dvc, "repro", "sample"], cwd=clone, env=env, capture_output=True, text=True)
    assert again.returncode == 0 and "didn't change, skipping" in again.stdout, again.stdout
    assert "Running stage" not in again.stdout


def _stage_layouts(repo_root, tmp_path, name, **sample):
    """The training scenes the sample stage writes for two-vehicle rows under ``sample`` overrides."""
    raw = default_params_raw(tmp_path)
    raw["sample"]["train"] = [{"vehicles": 2, "obstacles": 0, "scenarios": 60}]
    raw["sample"]["test"] = [{"vehicles": n, "obstacles": 2, "scenarios": 1} for n in (3, 6)]  # the report's rows
    raw["runtime"]["scenarios_per_combination"] = 1  # as many as the test rows hold
    for key, value in sample.items():
        if key == "layout":
            raw["sample"]["layout"].update(value)
        else:
            raw["sample"][key] = value
    (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(raw))
    result = _run_stage(repo_root, tmp_path / f"{name}.yaml", tmp_path / name)
    assert result.returncode == 0, result.stderr
    return [s for _, _, s in read_scenarios(tmp_path / name / "train.parquet")]


def test_the_stage_reads_the_sampler_mode_the_scene_shift_and_the_target_reach(repo_root, tmp_path):
    def along(scene):  # how far each target lies past the starts' centre, toward its far side
        centre = scene.starts[:, :2].mean(0)
        toward = centre - scene.starts[:, :2]
        return np.sum((scene.targets[:, :2] - centre) * toward, 1) / np.linalg.norm(toward, axis=1)

    plain = _stage_layouts(repo_root, tmp_path, "plain")
    unshifted = _stage_layouts(repo_root, tmp_path, "unshifted", layout={"scene_shift": 0.0})
    short = _stage_layouts(repo_root, tmp_path, "short", layout={"target_reach": 8.0})
    independent = _stage_layouts(repo_root, tmp_path, "independent", collision_mode=False)
    # collision_mode: every target past the centre (routes cross) against uniform independent targets
    assert all((along(s) >= -1e-9).all() for s in plain)
    assert np.mean([(along(s) < 0).any() for s in independent]) > 0.3
    w = LayoutParams().normal_half_width
    assert all(np.abs(s.starts[:, :2]).max() <= w for s in independent)
    # scene_shift: the same draws, moved as one by a vector of at most 10 m per axis
    for a, b in zip(plain, unshifted):
        offset = a.starts[:, :2] - b.starts[:, :2]
        np.testing.assert_allclose(offset, offset[:1].repeat(2, 0), atol=1e-9)
        np.testing.assert_allclose(a.targets[:, :2] - b.targets[:, :2], offset, atol=1e-9)
        assert np.abs(offset).max() <= 10.0
    assert np.abs(np.array([(a.starts - b.starts)[0, :2] for a, b in zip(plain, unshifted)])).max() > 5.0
    # target_reach: the distances past the centre stay within the reach (20 m by default)
    reach_short, reach_plain = (np.concatenate([along(s) for s in scenes]) for scenes in (short, plain))
    assert reach_short.max() <= 8.0 and reach_plain.max() > 15.0
