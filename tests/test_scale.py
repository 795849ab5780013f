"""The scale grid: arenas, step budgets, its own scenarios, the closed loop and the report table."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from default_params import default_params_raw

from multinav.data.scenario_sets import draw_scale, scenario_seed, scenario_split, scenarios_to_table
from multinav.params import ConfigError, parse_params
from multinav.world.arena import arena_max_steps
from multinav.world.combinations import combination_counts


def tiny(tmp_path, **scale):
    raw = default_params_raw(tmp_path)
    raw["scale"] = {
        "controllers": ["pursuit"],
        "scenarios_per_combination": 3,
        "fixed": {"start_half_width": 25.0, "target_reach": 20.0, "combinations": ["v8_o0", "v10_o0"]},
        "growing": {"start_half_width": 15.0, "target_reach": 20.0, "grows_from": 6,
                    "combinations": ["v10_o0", "v12_o3"]},
        **scale,
    }  # fmt: skip
    return parse_params(raw)


def test_step_budget_is_the_papers_at_30_m_and_grows_with_the_square():
    assert [arena_max_steps(w) for w in (15.0, 25.0, 15 * math.sqrt(50 / 6))] == [200, 300, 400]
    assert arena_max_steps(15.000001) == 300  # the budget rounds up, never down


def test_the_growing_arena_keeps_the_six_vehicle_density(tmp_path):
    params = tiny(tmp_path)
    growing, fixed = params.scale.growing, params.scale.fixed
    layout = growing.layout(params.sample.layout, 24)
    assert (layout.start_half_width, layout.target_reach) == (30.0, 40.0)  # x sqrt(24 / 6) = 2
    assert layout.scene_shift == 0.0 and layout.min_separation == params.sample.layout.min_separation
    assert 24 / (2 * layout.start_half_width) ** 2 == pytest.approx(6 / 30.0**2)  # vehicles per square metre
    assert fixed.layout(params.sample.layout, 20).start_half_width == 25.0
    assert (growing.max_steps(50), fixed.max_steps(20), growing.max_steps(6)) == (400, 300, 200)


def test_a_crowd_the_arena_cannot_hold_is_named(tmp_path):
    with pytest.raises(ConfigError, match="scale.fixed.combinations: v60_o0: at most 44 vehicles fit this arena"):
        tiny(tmp_path, fixed={"start_half_width": 25.0, "target_reach": 20.0, "combinations": ["v60_o0"]})


def test_scale_scenarios_have_their_own_streams_and_arena_geometry(tmp_path):
    params = tiny(tmp_path)
    rows = list(draw_scale(params.scale, params.sample.seed, params.sample.layout))
    assert len(rows) == 4 * 3
    ids = [r[0] for r in rows]
    assert ids[0] == "scale-fixed-v8_o0-000000" and "scale-growing-v12_o3-000002" in ids
    test_seeds = {scenario_seed(params.sample.seed, "test", c.vehicles, c.obstacles, i)
                  for c in params.sample.test for i in range(c.scenarios)}
    assert not test_seeds & {r[1] for r in rows}  # disjoint from the test split
    fixed10 = {r[1] for r in rows if r[0].startswith("scale-fixed-v10")}
    assert not fixed10 & {r[1] for r in rows if r[0].startswith("scale-growing-v10")}  # arenas differ too
    for scenario_id, _, scene in rows:
        arena = getattr(params.scale, scenario_split(scenario_id).removeprefix("scale-"))
        n = combination_counts(scene.key)[0]
        width = arena.start_half_width * arena.growth(n)
        assert np.abs(scene.starts[:, :2]).max() <= width + 1e-9  # no scene shift: starts in the square
        gaps = np.linalg.norm(scene.starts[:, None, :2] - scene.starts[None, :, :2], axis=-1)
        assert gaps[~np.eye(n, dtype=bool)].min() >= params.sample.layout.min_separation
    more = tiny(tmp_path, scenarios_per_combination=5)
    first = [r[0:2] for r in draw_scale(more.scale, more.sample.seed, more.sample.layout) if int(r[0][-6:]) < 3]
    assert [r[0:2] for r in rows] == first  # raising the count appends: the first ones stay
    table = scenarios_to_table(None, rows)
    assert set(table.column("split").to_pylist()) == {"scale-fixed", "scale-growing"}


def test_evaluate_scale_runs_each_arena_at_its_budget_and_names_missing_scenarios(tmp_path):
    from multinav.evaluation.scale_grid import evaluate_scale

    params = tiny(tmp_path)
    rows = list(draw_scale(params.scale, params.sample.seed, params.sample.layout))
    result = evaluate_scale("pursuit", None, params.scale, params.evaluate, params.world, rows)
    assert list(result) == ["fixed", "growing"] and list(result["growing"]) == ["v10_o0", "v12_o3"]
    row = result["growing"]["v12_o3"]
    assert (row["arena"], row["max_steps"], row["episodes"]) == ("growing", 300, 3)
    assert row["start_half_width"] == pytest.approx(15 * math.sqrt(2))
    assert row["step_efficiency"] is None  # no one-at-a-time rerun on the scale grid
    assert 0 <= row["success_to_goal"] <= 1 and row["radius"] is None
    with pytest.raises(ValueError, match="scale grid, arena growing: .*v12_o3"):
        evaluate_scale("pursuit", None, params.scale, params.evaluate, params.world, rows[:-1])


def test_each_combination_is_split_over_the_workers_with_the_same_result(tmp_path):
    from multinav.evaluation.scale_grid import arena_settings, evaluate_scale

    params = tiny(tmp_path)
    rows = list(draw_scale(params.scale, params.sample.seed, params.sample.layout))
    results = {}
    for workers in (1, 2):
        evaluate = params.evaluate.model_copy(update={"n_jobs": workers})
        sizes = {cfg.batch_size for combos in arena_settings(params.scale, evaluate).values()
                 for cfg in combos.values()}  # fmt: skip
        assert sizes == {math.ceil(3 / workers)}  # 3 scenarios per combination: 2 batches with 2 workers
        results[workers] = evaluate_scale("pursuit", None, params.scale, evaluate, params.world, rows)
    assert results[1] == results[2]


def test_the_stage_writes_nested_metrics_and_an_empty_file_for_others(tmp_path, repo_root):
    import yaml

    params = tiny(tmp_path)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params.model_dump(mode="json")))
    table = scenarios_to_table(None, draw_scale(params.scale, params.sample.seed, params.sample.layout))
    from multinav.data.scenario_sets import write_scenarios

    write_scenarios(table, tmp_path / "scale.parquet")

    def stage(arch, *extra):
        cmd = [sys.executable, str(repo_root / "pipeline/scale.py"), "--arch", arch, "--params", "params.yaml",
               "--scenarios", "scale.parquet", "--metrics", f"out/{arch}.json",
               "--filtered", f"out/{arch}_filtered.json", "--no-mlflow", *extra]  # fmt: skip
        return subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True)

    def written(name):
        return json.loads((tmp_path / "out" / f"{name}.json").read_text())

    done = stage("pursuit")
    assert done.returncode == 0, done.stderr
    metrics = written("pursuit")
    assert sorted(metrics["fixed"]) == ["v10_o0", "v8_o0"] and metrics["fixed"]["v8_o0"]["max_steps"] == 300
    assert written("pursuit_filtered") == {}  # the filter is off
    skipped = stage("original")
    assert skipped.returncode == 0 and written("original") == {} and written("original_filtered") == {}

    on = tiny(tmp_path, safety_filter={"enabled": True, "horizon": 4, "margin": 0.0})
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(on.model_dump(mode="json")))
    done = stage("pursuit")
    assert done.returncode == 0, done.stderr
    assert written("pursuit") == metrics  # the policy alone, as before
    filtered = written("pursuit_filtered")
    assert {a: sorted(k) for a, k in filtered.items()} == {a: sorted(k) for a, k in metrics.items()}
    assert filtered != metrics  # the filter changed some pursuit controls in these collision-prone scenes


def test_the_report_table_puts_anchors_beside_each_controller():
    from multinav.reporting.tables import scale_table

    row = {"success_to_goal": 0.5, "all_success_share": 0.1, "collision_rate": 0.002, "start_half_width": 25.0,
           "max_steps": 300}  # fmt: skip
    ours = {"agnn": {"fixed": {"v20_o0": row}}, "agnn_filtered": {"fixed": {"v20_o0": row}}, "mlp": {}}
    anchors = {"fixed": {"v20_o0": {"GNN": 0.16}, "v8_o0": {"GNN": 0.82}}, "growing": {"v50_o25": {"GCBF+": 0.48}}}
    lines = scale_table(ours, anchors).splitlines()
    head = ("| arena | vehicles | obstacles | start square, steps | A-GNN: success / all / coll. per m | "
            "A-GNN + safety filter: success / all / coll. per m | GNN | GCBF+ |")  # fmt: skip
    assert lines[0] == head
    assert "| fixed | 20 | 0 | 50 m, 300 | 0.500 / 0.100 / 2.00e-03 | 0.500 / 0.100 / 2.00e-03 | 0.16 | – |" in lines
    assert "| fixed | 8 | 0 | – | – | – | 0.82 | – |" in lines
    assert lines[-1] == "| growing | 50 | 25 | – | – | – | – | 0.48 |"
    from multinav.reporting.tables import _controller

    assert _controller("edge/agnn_filtered_aids") == "A-GNN (`edge`) + safety filter (aids)"
    assert _controller("original") == "released checkpoint"


def test_scale_radius_gates_the_released_models_graph(tmp_path):
    from multinav.evaluation.controllers import load_controller
    from multinav.world.batch import SceneBatch

    params = tiny(tmp_path, radius=6.0, fixed={"start_half_width": 25.0, "target_reach": 20.0,
                                               "combinations": ["v8_o0"]})  # fmt: skip
    (_, _, scene), *_ = draw_scale(params.scale, params.sample.seed, params.sample.layout)
    batch = SceneBatch.from_scenarios([scene])
    dense, _ = load_controller("original", None, params.world)
    gated, alone = load_controller("original", None, params.world, radius=params.scale.radius)
    assert dense.radius is None and gated.radius == alone.radius == 6.0
    graph = gated.graph(batch)
    src, dst = graph.edge_index.numpy()
    assert 0 < len(src) < len(dense.graph(batch).edge_index[0])  # the 50 m square leaves far pairs out
    assert not np.allclose(gated(batch), dense(batch))
