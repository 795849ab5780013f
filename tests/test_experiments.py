"""experiments/: data_scaling.py runs the same optimiser steps at every data share; obstacle_fit.py's bands."""

import importlib.util

import numpy as np
import pytest
from default_params import REPO, default_params_raw

from multinav.config import ConfigError


@pytest.fixture(scope="module")
def scaling():
    spec = importlib.util.spec_from_file_location("data_scaling", REPO / "experiments" / "data_scaling.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_smaller_share_runs_proportionally_more_epochs(scaling, tmp_path):
    raw = default_params_raw(tmp_path)
    raw["train"] = {**raw.get("train", {}), "max_epochs": 10, "lr_patience": 3, "early_stop": 6}
    quarter = scaling.scaled_params(raw, 0.25).train
    assert (quarter.data_fraction, quarter.max_epochs, quarter.lr_patience, quarter.early_stop) == (0.25, 40, 12, 24)
    whole = scaling.scaled_params(raw, 1.0).train
    assert (whole.data_fraction, whole.max_epochs, whole.lr_patience, whole.early_stop) == (1.0, 10, 3, 6)
    assert scaling.scaled_params(raw, 0.3).train.max_epochs == 34  # ceil(10 / 0.3)
    with pytest.raises(ConfigError, match="data_fraction"):
        scaling.scaled_params(raw, 1.5)


def test_summary_means_over_the_right_rows(scaling):
    rows = {
        "v1_o0": {"success_to_goal": 1.0, "collision_rate": None},
        "v3_o1": {"success_to_goal": 0.5, "collision_rate": 0.02},
        "v4_o0": {"success_to_goal": 0.2, "collision_rate": 0.04},
        "v6_o2": {"success_to_goal": 0.0, "collision_rate": 0.06},
    }
    s = scaling.summarise({"agnn": rows}, "agnn")
    assert s["success_all"] == pytest.approx(0.425)
    assert s["success_3plus"] == pytest.approx(0.7 / 3)
    assert s["success_4to6"] == pytest.approx(0.1)
    assert s["collision_rate"] == pytest.approx(0.04)  # rows without a rate are left out


def test_learning_curve_figure_is_written(scaling, tmp_path):
    summary = {"success_all": 0.4, "success_3plus": 0.3, "success_4to6": 0.2, "collision_rate": 0.01}
    results = {
        share: {"samples": {"agnn": n, "mlp": n}, "summary": {"agnn": summary, "mlp": summary}}
        for share, n in (("0.5", 100), ("1", 200))
    }
    path = scaling.plot_learning_curve(results, ["agnn", "mlp"], tmp_path / "curve.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_obstacle_breakdown_means_each_band():
    spec = importlib.util.spec_from_file_location("obstacle_fit", REPO / "experiments" / "obstacle_fit.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    gap = np.array([0.5, 1.5, 3.0, 9.0, 20.0])
    err = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0], [9.0, 10.0]])
    (bands,) = module.obstacle_breakdown({"m": err}, gap).values()
    assert [b["vehicles"] for b in bands] == [2, 1, 0, 2]
    assert (bands[0]["pedal"], bands[0]["steer"]) == (2.0, 3.0)
    assert bands[2]["steer"] is None and bands[3]["steer"] == 9.0
