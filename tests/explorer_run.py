"""A small run for the explorer's tests: a test scenario table under ``root/data/scenarios``."""

from pathlib import Path

import numpy as np

from multinav.data.scenario_sets import draw_split, scenarios_to_table, write_scenarios
from multinav.params import Combination, load_params

COMBINATIONS = [(1, 0, 1), (3, 2, 2)]


def make_run(root: Path, params_file: Path):
    """(params, the scenario rows) of a run at ``root`` holding only test scenarios."""
    params = load_params(params_file)
    combos = [Combination(vehicles=n, obstacles=m, scenarios=k) for n, m, k in COMBINATIONS]
    rows = list(draw_split("test", combos, params.sample.seed, params.sample.layout))
    (root / "data" / "scenarios").mkdir(parents=True)
    write_scenarios(scenarios_to_table("test", rows), root / "data" / "scenarios" / "test.parquet")
    return params, rows


def scene_json(scenario) -> dict:
    return {"states": np.asarray(scenario.starts).tolist(), "targets": np.asarray(scenario.targets).tolist(),
            "obstacles": np.asarray(scenario.obstacles).reshape(-1, 3).tolist()}  # fmt: skip
