"""experiments/: data_scaling.py runs the same optimiser steps at every data share; obstacle_fit.py's bands;
collision_mining.py's shared-samples mode and its A-GNN lead count."""

import importlib.util
import json

import numpy as np
import pytest
from default_params import REPO, default_params_file, default_params_raw

from multinav.config import ConfigError


def script(name: str):
    """The module of ``experiments/{name}.py`` (the folder is not a package)."""
    spec = importlib.util.spec_from_file_location(name, REPO / "experiments" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def scaling():
    return script("data_scaling")


@pytest.fixture(scope="module")
def mining():
    return script("collision_mining")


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
    module = script("obstacle_fit")
    gap = np.array([0.5, 1.5, 3.0, 9.0, 20.0])
    err = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0], [9.0, 10.0]])
    (bands,) = module.obstacle_breakdown({"m": err}, gap).values()
    assert [b["vehicles"] for b in bands] == [2, 1, 0, 2]
    assert (bands[0]["pedal"], bands[0]["steer"]) == (2.0, 3.0)
    assert bands[2]["steer"] is None and bands[3]["steer"] == 9.0


def test_agnn_lead_counts_rows_against_the_best_rival(mining):
    def rows(*cells):
        keys = ("v1_o0", "v1_o2", "v3_o1", "v4_o0", "v5_o3")
        return {k: {"success_to_goal": s, "collision_rate": c} for k, (s, c) in zip(keys, cells, strict=True)}

    final = {
        "agnn": rows((0.9, None), (0.8, 0.01), (0.6, 0.02), (0.5, 0.03), (0.3, 0.05)),
        "mlp": rows((1.0, None), (0.7, 0.02), (0.5, 0.02), (0.6, 0.01), (0.2, 0.06)),
        "gain": rows((0.5, None), (0.9, 0.03), (0.6, 0.04), (0.4, 0.05), (0.1, 0.07)),
    }
    lead = mining.agnn_lead(final)
    # 3+ vehicle rows: v3_o1 ties GAIN (a tie does not beat), v4_o0 loses to the MLP, v5_o3 wins
    assert lead["success_best_3plus"] == "1 of 3"
    assert [b[:2] for b in lead["behind"]] == [["v3_o1", "gain"], ["v4_o0", "mlp"]]
    # collision rates in every row that has one: lowest or tied in v1_o2, v3_o1, v5_o3, not v4_o0
    assert lead["collisions_lowest"] == "3 of 4"


def test_read_back_needs_every_round(mining, tmp_path):
    entries = [{"round": r, "mined_samples": 10 * r} for r in range(3)]
    (tmp_path / "results.json").write_text(json.dumps({"agnn": entries}))
    assert mining.read_back("agnn", tmp_path, 2) == entries
    assert mining.read_back("agnn", tmp_path, 1) == entries[:2]
    assert mining.read_back("agnn", tmp_path, 3) is None
    assert mining.read_back("mlp", tmp_path, 1) is None
    assert mining.read_back("agnn", tmp_path / "absent", 1) is None


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--mined-by", "agnn"], "--mined-by needs --mined-in"),
        (["--mined-by", "agnn", "--mined-in", "OUT"], "--mined-by needs --mined-in"),
        (["--mined-by", "agnn", "--mined-in", "SOURCE", "--rounds", "3"], "lacks rounds 1-3"),
        (["--mined-in", "SOURCE"], "--mined-in needs --mined-by"),
    ],
)
def test_shared_samples_mode_refuses_bad_arguments_before_any_work(
    mining, tmp_path, monkeypatch, capsys, extra, message
):
    source = tmp_path / "source"
    (source / "r1").mkdir(parents=True)
    (source / "r1" / "agnn_mined.parquet").write_bytes(b"")
    (source / "results.json").write_text(json.dumps({"agnn": [{"round": 0}, {"round": 1}]}))
    for arch in ("agnn", "mlp"):
        (tmp_path / "models" / arch).mkdir(parents=True)
        (tmp_path / "models" / arch / "best.pt").write_bytes(b"")
    (tmp_path / "labels").mkdir()
    paths = {"OUT": str(tmp_path / "out"), "SOURCE": str(source)}
    argv = ["collision_mining.py", "--params", str(default_params_file(tmp_path)), "--labels", str(tmp_path / "labels"),
            "--models", str(tmp_path / "models"), "--out", paths["OUT"], "--archs", "mlp"]  # fmt: skip
    argv += [paths.get(a, a) for a in extra]
    monkeypatch.setattr("sys.argv", argv)
    with pytest.raises(SystemExit) as exit_:
        mining.main()
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # nothing was written


