"""The label stage: shards, determinism across workers and backends, resume after SIGKILL, bad input."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from default_params import default_params_raw

from multinav.data.labels import LABEL_SCHEMA, label_files, labels_digest
from multinav.data.scenario_sets import draw_split, read_scenarios, scenarios_to_table, write_scenarios
from multinav.expert import solvers
from multinav.expert.labeling import LabelingError, run_labeling
from multinav.params import Combination, ConfigError, LayoutParams, load_params
from multinav.training.imitation_set import load_imitation_set
from multinav.world.dynamics import BicycleModel

REPO = Path(__file__).resolve().parents[1]

COMBOS = [(1, 0, 2), (2, 1, 2)]


def make_inputs(tmp_path, combos=COMBOS, **label_overrides):
    """A params file for a tiny, fast labeling run and its training scenarios."""
    raw = default_params_raw(tmp_path)
    raw["sample"]["train"] = [{"vehicles": v, "obstacles": o, "scenarios": k} for v, o, k in combos]
    raw["expert"].update(horizon=6, solver="slsqp")
    raw["label"]["noise"]["noise_free_steps"] = 2  # noise from step 2 (8 steps in all)
    raw["label"].update(steps=8, n_jobs=1, trajectories_per_shard=1, **label_overrides)
    params_path = tmp_path / "params.yaml"
    params_path.write_text(yaml.safe_dump(raw))
    params = load_params(params_path)
    rows = draw_split("train", [Combination(vehicles=v, obstacles=o, scenarios=k) for v, o, k in combos], 0,
                      LayoutParams())  # fmt: skip
    scenarios = tmp_path / "train.parquet"
    write_scenarios(scenarios_to_table("train", rows), scenarios)
    return params_path, params, scenarios


def shard_bytes(directory):
    return {p.name: p.read_bytes() for p in label_files(directory)}


def test_shards_hold_every_sample_and_the_summary_adds_up(tmp_path):
    _, params, scenarios = make_inputs(tmp_path)
    summary = run_labeling(params, scenarios, tmp_path / "labels", progress=False)
    files = label_files(tmp_path / "labels")
    assert [p.name for p in files] == ["v1_o0-0000.parquet", "v1_o0-0001.parquet", "v2_o1-0000.parquet",
                                       "v2_o1-0001.parquet"]  # fmt: skip
    total = 0
    for path in files:
        table = pq.read_table(path)
        assert table.schema.equals(LABEL_SCHEMA, check_metadata=False)
        receipt = json.loads(path.with_suffix(".json").read_text())
        assert table.num_rows == receipt["rows"] == sum(t["samples"] for t in receipt["trajectories"])
        assert table["step"].to_pylist() == list(range(table.num_rows))  # one trajectory per shard
        plans = np.asarray(table["controls"].to_pylist())
        assert plans.shape == (table.num_rows, 6, table["n_vehicles"][0].as_py(), 2)
        assert np.all(np.abs(plans[..., 0]) <= 1.0) and np.all(np.abs(plans[..., 1]) <= 0.8)
        total += table.num_rows
    assert summary["total"]["samples"] == total
    assert summary["total"]["trajectories"] == 4
    assert set(summary["combinations"]) == {"v1_o0", "v2_o1"}
    written = (tmp_path / "labels" / "summary.json").read_text()
    assert json.loads(written) == summary
    # a rerun with every shard complete computes nothing and rewrites the same summary (DVC: unchanged)
    assert run_labeling(params, scenarios, tmp_path / "labels", progress=False) == summary
    assert (tmp_path / "labels" / "summary.json").read_text() == written


def test_without_noise_each_state_is_the_model_step_of_the_previous(tmp_path):
    _, params, scenarios = make_inputs(tmp_path, noise={"enabled": False})
    run_labeling(params, scenarios, tmp_path / "labels", progress=False)
    model = BicycleModel.from_params(params.world)
    starts = {sid: s.starts for sid, _, s in read_scenarios(scenarios)}
    for path in label_files(tmp_path / "labels"):
        table = pq.read_table(path)
        states = np.asarray(table["states"].to_pylist())
        first = np.asarray(table["controls"].to_pylist())[:, 0]
        np.testing.assert_array_equal(states[0], starts[table["scenario_id"][0].as_py()])
        np.testing.assert_allclose(states[1:], model.step(states[:-1], first[:-1]), atol=1e-12)


def test_two_workers_give_the_same_bytes_as_one(tmp_path):
    _, params, scenarios = make_inputs(tmp_path)
    run_labeling(params, scenarios, tmp_path / "one", progress=False)
    two = params.model_copy(update={"label": params.label.model_copy(update={"n_jobs": 2})})
    run_labeling(two, scenarios, tmp_path / "two", progress=False)
    assert shard_bytes(tmp_path / "one") == shard_bytes(tmp_path / "two")


@pytest.mark.slow
def test_dask_cluster_gives_the_same_rows_as_joblib(tmp_path):
    distributed = pytest.importorskip("distributed")
    _, params, scenarios = make_inputs(tmp_path)
    run_labeling(params, scenarios, tmp_path / "joblib", progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        label = params.label.model_copy(update={"backend": "dask", "scheduler_address": cluster.scheduler_address})
        run_labeling(params.model_copy(update={"label": label}), scenarios, tmp_path / "dask", progress=False)
        assert shard_bytes(tmp_path / "dask") == shard_bytes(tmp_path / "joblib")
        # a checkout whose labelling code differs from the workers' (here: the client's, patched)
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr("multinav.expert.labeling.code_fingerprint", lambda entries: "edited code")
            with pytest.raises(LabelingError, match="run other labelling code than this checkout"):
                run_labeling(params.model_copy(update={"label": label}), scenarios, tmp_path / "other", progress=False)
    assert not list((tmp_path / "other").glob("v*"))


@pytest.mark.slow
def test_a_run_killed_mid_way_resumes_to_the_uninterrupted_result(tmp_path):
    params_path, params, scenarios = make_inputs(tmp_path, combos=[(1, 0, 3), (2, 0, 3)])
    reference = tmp_path / "reference"
    run_labeling(params, scenarios, reference, progress=False)

    out = tmp_path / "killed"
    cmd = [sys.executable, str(REPO / "pipeline/label.py"), "--params", str(params_path), "--scenarios",
           str(scenarios), "--out", str(out), "--no-progress"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.glob("*.json"))) < 2:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(out.glob("v*.json")))
    assert 0 < done < 6, f"the kill should land mid-run, {done} of 6 shards were complete"
    # what a kill between the two writes of a shard leaves: a data file without a receipt
    (out / "v2_o0-0002.parquet").write_bytes(b"truncated")
    (out / ".v2_o0-0001.parquet.999.tmp").write_bytes(b"partial")

    rerun = subprocess.run(cmd, capture_output=True, text=True, check=True)
    assert f"{done} complete shards kept" in rerun.stdout
    assert shard_bytes(out) == shard_bytes(reference)
    assert not list(out.glob(".*.tmp"))


def test_changed_params_relabel_and_larger_mixes_keep_finished_shards(tmp_path):
    _, params, scenarios = make_inputs(tmp_path)
    out = tmp_path / "labels"
    run_labeling(params, scenarios, out, progress=False)
    before = shard_bytes(out)
    reseeded = params.model_copy(update={"label": params.label.model_copy(update={"seed": 7})})
    run_labeling(reseeded, scenarios, out, progress=False)
    after = shard_bytes(out)
    assert after.keys() == before.keys() and all(after[k] != before[k] for k in before)

    (tmp_path / "more").mkdir()
    _, _, more = make_inputs(tmp_path / "more", combos=[(1, 0, 3), (2, 1, 2)])
    stamps = {p.name: p.stat().st_mtime_ns for p in label_files(out)}
    run_labeling(reseeded, more, out, progress=False)
    kept = {p.name: p.stat().st_mtime_ns for p in label_files(out)}
    assert "v1_o0-0002.parquet" in kept
    assert all(kept[name] == stamp for name, stamp in stamps.items())


def test_shards_of_other_code_are_relabelled_and_shards_of_the_same_code_kept(tmp_path, monkeypatch):
    """The receipts carry the labelling code's fingerprint (multinav.provenance): after an edit of
    that code, `dvc repro` reruns the stage and every shard is labelled again."""
    _, params, scenarios = make_inputs(tmp_path)
    out = tmp_path / "labels"
    run_labeling(params, scenarios, out, progress=False)
    receipts = {p.name: p.stat().st_mtime_ns for p in out.glob("v*.json")}
    run_labeling(params, scenarios, out, progress=False)
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("v*.json")} == receipts
    samples = {p.name: p.read_bytes() for p in out.glob("v*.parquet")}
    monkeypatch.setattr("multinav.expert.labeling.code_fingerprint", lambda entries: "other code")
    run_labeling(params, scenarios, out, progress=False)
    again = {p.name: p.stat().st_mtime_ns for p in out.glob("v*.json")}
    assert again.keys() == receipts.keys() and all(again[k] != receipts[k] for k in receipts)
    assert {p.name: p.read_bytes() for p in out.glob("v*.parquet")} == samples  # the same code in fact


@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        (("expert", "horizon"), 0, "expert.horizon"),
        (("expert", "solver"), "newton", "expert.solver"),
        (("expert", "control_lower"), [1.0, 0.5], "expert"),
    ],
)
def test_bad_input_fails_before_any_labeling(tmp_path, path, value, needle):
    params_path, _, scenarios = make_inputs(tmp_path)
    raw = yaml.safe_load(params_path.read_text())
    raw[path[0]][path[1]] = value
    if path[1] == "control_lower":
        raw["expert"]["control_upper"] = [-1.0, 0.8]  # pedal bounds inverted
    params_path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        load_params(params_path)
    out = tmp_path / "labels"
    result = subprocess.run(
        [sys.executable, str(REPO / "pipeline/label.py"), "--params", str(params_path), "--scenarios",
         str(scenarios), "--out", str(out)], capture_output=True, text=True)  # fmt: skip
    assert result.returncode != 0 and needle in result.stderr
    assert not out.exists()


def test_an_exception_inside_one_solve_is_recorded_and_the_run_goes_on(tmp_path, monkeypatch):
    _, params, scenarios = make_inputs(tmp_path, max_failure_share=0.5)
    calls = {"n": 0}
    real = solvers.SlsqpSolver._solve

    def sometimes_broken(self, problem, warm, previous, started):
        calls["n"] += 1
        if calls["n"] % 5 == 0:
            raise RuntimeError("injected failure")
        return real(self, problem, warm, previous, started)

    monkeypatch.setattr(solvers.SlsqpSolver, "_solve", sometimes_broken)
    summary = run_labeling(params, scenarios, tmp_path / "labels", progress=False)
    table = pq.read_table(label_files(tmp_path / "labels"))
    status = np.array(table["status"].to_pylist())
    errors = status == "error"
    assert errors.sum() == calls["n"] // 5 > 0
    assert all("injected failure" in m for m in np.array(table["message"].to_pylist())[errors])
    assert all(np.isfinite(np.asarray(plan)).all() for plan in table["controls"].to_pylist())
    assert summary["total"]["failure_share"] == pytest.approx(errors.mean())
    data, _ = load_imitation_set(tmp_path / "labels", seed=0)
    assert len(data) == table.num_rows - errors.sum()


def test_the_imitation_set_is_the_first_control_of_every_good_sample(tmp_path):
    _, params, scenarios = make_inputs(tmp_path)
    out = tmp_path / "labels"
    run_labeling(params, scenarios, out, progress=False)
    data, digest = load_imitation_set(out, seed=0)
    rows = pq.read_table(label_files(out)).to_pylist()
    assert len(data) == len(rows) and data.n_trajectories == 4
    by_key = {(r["scenario_id"], r["step"]): r for r in rows}
    for k in range(len(data)):
        n = data.vehicle_mask[k].sum()
        candidates = [r for r in rows if np.allclose(np.asarray(r["states"]), data.states[k, :n])]
        assert len(candidates) == 1
        row = by_key[(candidates[0]["scenario_id"], candidates[0]["step"])]
        np.testing.assert_array_equal(data.controls[k, :n], np.asarray(row["controls"])[0])
        m = data.obstacle_mask[k].sum()
        np.testing.assert_array_equal(data.obstacles[k, :m], np.asarray(row["obstacles"]).reshape(-1, 3))
    assert digest == labels_digest(out)
    first = label_files(out)[0]
    table = pq.read_table(first)
    pq.write_table(table.slice(0, table.num_rows - 1), first)
    assert labels_digest(out) != digest


def directory_bytes(directory):
    return {p.name: p.read_bytes() for p in sorted(Path(directory).iterdir())}


def test_every_file_of_the_label_set_is_a_function_of_params_and_scenarios(tmp_path):
    # wall times live beside the set, so a repeat, a resume and a fresh run hash the same
    _, params, scenarios = make_inputs(tmp_path)
    first, second = tmp_path / "a" / "labels", tmp_path / "b" / "labels"
    run_labeling(params, scenarios, first, progress=False, timing_path=tmp_path / "a" / "timing.json")
    run_labeling(params, scenarios, second, progress=False)
    assert directory_bytes(first) == directory_bytes(second)
    before = directory_bytes(first)
    (first / "v2_o1-0001.json").unlink()  # as if killed before the receipt: the shard is redone
    run_labeling(params, scenarios, first, progress=False, timing_path=tmp_path / "a" / "timing.json")
    assert directory_bytes(first) == before
    timing = json.loads((tmp_path / "a" / "timing.json").read_text())
    assert timing["total"]["timed_samples"] == sum(pq.read_metadata(p).num_rows for p in label_files(first))
    assert timing["total"]["ms_per_step"] > 0 and set(timing["combinations"]) == {"v1_o0", "v2_o1"}
    assert all(p.name.endswith(".json") for p in (tmp_path / "a" / "labels.times").iterdir())


def test_a_truncated_shard_is_relabelled_and_the_loader_names_an_unreadable_one(tmp_path):
    _, params, scenarios = make_inputs(tmp_path)
    out = tmp_path / "labels"
    run_labeling(params, scenarios, out, progress=False)
    good = directory_bytes(out)
    shard = out / "v2_o1-0000.parquet"
    with open(shard, "r+b") as handle:
        handle.truncate(shard.stat().st_size // 2)
    with pytest.raises(ValueError, match="v2_o1-0000.parquet: unreadable label shard"):
        load_imitation_set(out, seed=0)
    run_labeling(params, scenarios, out, progress=False)
    assert directory_bytes(out) == good
    # an altered byte that still parses is caught too: the receipt's sha256 no longer matches
    table = pq.read_table(shard)
    pq.write_table(table.slice(0, table.num_rows - 1), shard, compression="zstd")
    run_labeling(params, scenarios, out, progress=False)
    assert directory_bytes(out) == good


def test_too_many_failed_solves_stop_the_stage_and_keep_the_good_shards(tmp_path, monkeypatch):
    _, params, scenarios = make_inputs(tmp_path)
    out = tmp_path / "labels"
    run_labeling(params, scenarios, out, progress=False)
    good = directory_bytes(out)
    (out / "v2_o1-0000.json").unlink()  # one shard left to do, the rest complete
    real = solvers.SlsqpSolver._solve

    def broken_for_two(self, problem, warm, previous, started):
        if problem.n_vehicles == 2:
            raise RuntimeError("injected failure")
        return real(self, problem, warm, previous, started)

    monkeypatch.setattr(solvers.SlsqpSolver, "_solve", broken_for_two)
    with pytest.raises(LabelingError, match=r"v2_o1-0000: 8 of 8 solves failed.*max_failure_share"):
        run_labeling(params, scenarios, out, progress=False)
    left = directory_bytes(out)
    assert "v2_o1-0000.json" not in left
    assert {k: v for k, v in good.items() if k not in ("v2_o1-0000.json", "summary.json")} == {
        k: v for k, v in left.items() if k != "summary.json"}
