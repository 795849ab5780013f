"""multinav compare: metrics files side by side, the lead count, the paper's columns."""

import json
from pathlib import Path

import pytest

from multinav.cli import main
from multinav.reporting import compare as compare_module


def test_compare_pairs_lead_and_table(tmp_path):
    pairs = compare_module.parse_pairs(["agnn=a.json", "mlp=b/c.json"])
    assert pairs == {"agnn": Path("a.json"), "mlp": Path("b/c.json")}
    for bad in (["agnn"], ["=a.json"], ["agnn="], ["agnn=a", "agnn=b"]):
        with pytest.raises(ValueError):
            compare_module.parse_pairs(bad)
    metrics = {
        "agnn": {"v1_o1": {"success_to_goal": 0.5, "collision_rate": 0.01},
                 "v3_o0": {"success_to_goal": 0.7, "collision_rate": 0.02},
                 "v4_o1": {"success_to_goal": 0.4, "collision_rate": 0.05}},
        "mlp": {"v1_o1": {"success_to_goal": 0.9, "collision_rate": 0.03},
                "v3_o0": {"success_to_goal": 0.6, "collision_rate": 0.02},
                "v4_o1": {"success_to_goal": 0.4, "collision_rate": 0.04}},
    }  # fmt: skip
    result = compare_module.lead(metrics, "agnn")
    assert result["success_best_3plus"] == [1, 2]  # v3_o0 won, v4_o1 tied (not a win); v1_o1 is not checked
    assert result["success_behind"] == [["v4_o1", "mlp", 0.4, 0.4]]
    assert result["collisions_lowest"] == [2, 3] and result["collisions_above"][0][0] == "v4_o1"
    table = compare_module.row_table(metrics).splitlines()
    assert table[0] == "| row | agnn success | mlp success | agnn coll./m | mlp coll./m |"
    assert table[3] == "| v3_o0 | 0.700 | 0.600 | 2.00e-02 | 2.00e-02 |"


def test_multinav_compare_refuses_mismatched_files_and_writes_nothing(tmp_path, capsys):
    (tmp_path / "a.json").write_text(json.dumps({"v1_o0": {"success_to_goal": 1.0, "collision_rate": None}}))
    (tmp_path / "b.json").write_text(json.dumps({"v2_o0": {"success_to_goal": 1.0, "collision_rate": None}}))
    cases = [
        ([f"agnn={tmp_path / 'a.json'}", f"mlp={tmp_path / 'b.json'}"], "cover different combinations"),
        ([f"agnn={tmp_path / 'a.json'}", f"mlp={tmp_path / 'none.json'}"], "no such metrics file"),
        ([f"mlp={tmp_path / 'a.json'}"], "the leader agnn is not among"),
        (["agnn"], "expected NAME=FILE"),
    ]
    for pairs, message in cases:
        assert main(["compare", *pairs, "--out", str(tmp_path / "out.md")]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "out.md").exists()
    assert main(["compare", f"agnn={tmp_path / 'a.json'}", "--out", str(tmp_path / "out.md")]) == 0
    assert "agnn: best success in 0 of 0 rows" in (tmp_path / "out.md").read_text()


def test_compare_paper_columns_are_table_one():
    columns = compare_module.paper_columns(["agnn", "mlp"], ["v3_o1", "v6_o2"])
    assert list(columns) == ["paper agnn", "paper mlp"]
    assert columns["paper agnn"]["v3_o1"]["success_to_goal"] == 0.9706  # Table I, 3 vehicles 1 obstacle
    assert columns["paper mlp"]["v3_o1"]["collision_rate"] == 0.018927
