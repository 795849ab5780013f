"""The runtime table: every controller timed on the same scenes, read through the stage's params."""

import torch
import yaml
from default_params import default_params_raw

import multinav.evaluation.timing as runtime
from multinav.data.scenario_sets import draw_split
from multinav.evaluation.timing import runtime_table
from multinav.models.registry import build_model
from multinav.params import Combination, LayoutParams, ModelParams, load_stage_params
from multinav.training.resume import save_training_checkpoint


def test_runtime_table_times_the_expert_the_release_and_every_trained_model(tmp_path, monkeypatch):
    raw = default_params_raw(tmp_path)
    raw["runtime"].update(scenarios_per_combination=1, steps=3, warmup=1, expert_max_vehicles=1, threads=2)
    raw["expert"]["horizon"] = 5
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw))
    params = load_stage_params(tmp_path / "params.yaml", "runtime")  # reads only what it declares
    rows = list(draw_split("test", [Combination(vehicles=v, obstacles=o, scenarios=2) for v, o in [(1, 1), (2, 0)]],
                           0, LayoutParams()))  # fmt: skip
    (tmp_path / "models" / "mlp").mkdir(parents=True)
    save_training_checkpoint(tmp_path / "models" / "mlp" / "best.pt", build_model("mlp", ModelParams(hidden=8)),
                             "mlp", ModelParams(hidden=8), {})  # fmt: skip
    said, timed, threads = [], [], torch.get_num_threads()
    real = runtime.time_closed_loop

    def recorded(controller, scenarios, *args):
        timed.append((len(scenarios), torch.get_num_threads()))
        return real(controller, scenarios, *args)

    monkeypatch.setattr(runtime, "time_closed_loop", recorded)
    try:
        table = runtime_table(params, rows, tmp_path / "models", log=said.append)
    finally:
        torch.set_num_threads(threads)
    assert set(timed) == {(1, 2)}  # runtime.scenarios_per_combination scenes, on runtime.threads threads
    assert set(table) == {"v1_o1", "v2_o0", "_meta"}
    assert set(table["v1_o1"]) == {"expert", "expert_median", "original", "original_median", "mlp", "mlp_median"}
    assert "expert" not in table["v2_o0"]  # beyond expert_max_vehicles
    assert all(v > 0 for row in ("v1_o1", "v2_o0") for v in table[row].values())
    assert table["_meta"]["steps_per_scenario"] == 3 and table["_meta"]["expert_horizon"] == 5
    assert any("no checkpoint for agnn" in line for line in said)
