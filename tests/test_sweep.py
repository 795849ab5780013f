"""multinav sweep: DVC experiments grouped by one params key, read from the real `dvc exp show`."""

import json
import math
import os
import sys

import pytest
from dvc_repo import git_dvc_repo

from multinav.cli import main
from multinav.reporting.sweep import read_points, sweep, sweep_table

STAGE = """
import json, yaml
train = yaml.safe_load(open("params.yaml"))["train"]
f, seed = train["data_fraction"], train["seed"]
json.dump({"success": 0.8 * f + 0.01 * seed, "rows": 2}, open("reports/summary/agnn.json", "w"))
json.dump({"success": 0.5 * f, "rows": 2}, open("reports/summary/mlp.json", "w"))
"""


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    """A git + DVC repository whose one stage writes two models' summaries from the params, with
    three experiments beside the baseline (f = 1, seed 0): f = 0.25 at seeds 0 and 1, f = 0.5."""
    root = tmp_path_factory.mktemp("sweep")
    sh, dvc = git_dvc_repo(root)
    (root / "params.yaml").write_text("train:\n  data_fraction: 1.0\n  seed: 0\n")
    (root / "stage.py").write_text(STAGE)
    (root / "reports" / "summary").mkdir(parents=True)
    (root / "dvc.yaml").write_text(
        "stages:\n  evaluate:\n    cmd: python stage.py\n    deps: [stage.py]\n    params: [train]\n"
        "    metrics:\n      - reports/summary/agnn.json: {cache: false}\n"
        "      - reports/summary/mlp.json: {cache: false}\n"
    )
    sh(dvc, "repro", "-q")
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "baseline")
    for name, f, seed in (("q0", 0.25, 0), ("q1", 0.25, 1), ("half", 0.5, 0)):
        sh(dvc, "exp", "run", "-q", "-n", name, "-S", f"train.data_fraction={f}", "-S", f"train.seed={seed}")
    sh("git", "checkout", "-q", "--", ".")  # the workspace back at the baseline
    listing = json.loads(sh(dvc, "exp", "show", "--json"))
    return root, listing


def test_points_carry_every_experiment_and_the_baseline(repo):
    _, listing = repo
    points = {p.name: p for p in read_points(listing)}
    assert set(points) == {"q0", "q1", "half", next(c["name"] for c in listing if c["rev"] != "workspace")}
    assert points["q1"].params["train.seed"] == 1
    assert points["q1"].summaries["agnn"]["success"] == pytest.approx(0.8 * 0.25 + 0.01)
    assert len(read_points(listing, baseline=False)) == 3


def test_values_group_points_with_mean_and_sample_sd(repo):
    _, listing = repo
    result = sweep(read_points(listing), "train.data_fraction", "success")
    assert result["values"] == [0.25, 0.5, 1.0]
    assert result["models"] == ["agnn", "mlp"]
    quarter = result["cells"][0.25]["agnn"]
    assert (quarter.n, quarter.mean) == (2, pytest.approx(0.205))
    assert quarter.sd == pytest.approx(0.01 / math.sqrt(2))  # two points 0.01 apart
    assert result["cells"][0.5]["mlp"].mean == pytest.approx(0.25)
    assert result["cells"][1.0]["agnn"].mean == pytest.approx(0.8)
    everything = result["cells"]["all"]["mlp"]
    assert (everything.n, everything.mean) == (4, pytest.approx(0.5 * (0.25 + 0.25 + 0.5 + 1.0) / 4))
    table = sweep_table(result)
    assert "| 0.25 | q0, q1 | 0.205 ± 0.007 (2) | 0.125 ± 0.000 (2) |" in table.replace("q1, q0", "q0, q1")


def test_the_command_runs_dvc_and_writes_table_numbers_and_figure(repo, monkeypatch, capsys):
    root, _ = repo
    monkeypatch.chdir(root)
    monkeypatch.setenv("PATH", f"{os.path.dirname(sys.executable)}:{os.environ['PATH']}")
    out = root / "sweeps" / "data.md"
    assert main(["sweep", "train.data_fraction", "--models", "agnn", "--out", str(out),
                 "--figure", str(root / "sweeps" / "data.png")]) == 0  # fmt: skip
    assert "| 0.5 | half | 0.400 |" in capsys.readouterr().out
    assert json.loads(out.with_suffix(".json").read_text())["cells"]["1.0"]["agnn"]["mean"] == pytest.approx(0.8)
    assert (root / "sweeps" / "data.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train.lr"], "no experiment has the params key 'train.lr'"),
        (["train.seed", "--metric", "succes"], "no summary has the metric 'succes' (there are: rows, success)"),
    ],
)
def test_an_unknown_key_or_metric_is_named(repo, tmp_path, capsys, argv, message):
    _, listing = repo
    saved = tmp_path / "show.json"
    saved.write_text(json.dumps(listing))
    assert main(["sweep", *argv, "--from", str(saved), "--out", str(tmp_path / "t.md")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "t.md").exists()


def test_a_key_with_words_for_values_has_a_table_but_no_figure(tmp_path):
    listing = [{"rev": "abc1234", "name": "main", "data": {
        "params": {"params.yaml": {"data": {"expert": {"solver": "ipopt"}}}},
        "metrics": {"reports/summary/agnn.json": {"data": {"success": 0.5}}}}}]  # fmt: skip
    result = sweep(read_points(listing), "expert.solver", "success")
    assert "| ipopt | main | 0.500 |" in sweep_table(result)
    from multinav.reporting.figures import sweep_curve

    with pytest.raises(ValueError, match="not numbers"):
        sweep_curve(result, tmp_path / "x.png")


def test_models_an_experiment_did_not_rerun_are_left_out_unless_named():
    # An experiment that reruns train@mlp and evaluate@mlp carries every other summary over from
    # its baseline; a column of those would read as measured at each value.
    def point(name, f, mlp):
        return {"rev": name, "name": name, "data": {
            "params": {"params.yaml": {"data": {"train": {"data_fraction": f}}}},
            "metrics": {"reports/summary/mlp.json": {"data": {"success": mlp}},
                        "reports/summary/agnn.json": {"data": {"success": 0.42, "rows": 25}}}}}  # fmt: skip
    listing = [point("main", 1.0, 0.422), point("q", 0.25, 0.428), point("h", 0.5, 0.432)]
    result = sweep(read_points(listing), "train.data_fraction", "success")
    assert (result["models"], result["unchanged"]) == (["mlp"], ["agnn"])
    named = sweep(read_points(listing), "train.data_fraction", "success", models=["agnn", "mlp"])
    assert (named["models"], named["unchanged"]) == (["agnn", "mlp"], [])
    chosen = sweep(read_points(listing), "train.data_fraction", "success", models=["mlp"])
    assert (chosen["models"], chosen["unchanged"]) == (["mlp"], [])  # not asked for is not "not rerun"
    alone = sweep(read_points(listing[:1]), "train.data_fraction", "success")
    assert alone["models"] == ["agnn", "mlp"]


def test_unfinished_experiments_are_left_out_and_other_settings_get_lines_of_their_own(tmp_path):
    def point(name, seed, count, success, state=None):
        chosen = {"train": {"seed": seed}, "evaluate": {"scenarios": count, "n_jobs": 1}}
        entry = {"rev": name, "name": name, "data": {
            "params": {"params.yaml": {"data": chosen}},
            "metrics": {"reports/summary/agnn.json": {"data": {"success": success}}}}}  # fmt: skip
        return {"executor": {"state": state}, "revs": [entry]} if state else entry

    base = point("main", 0, 500, 0.424)
    base["experiments"] = [point("s0", 0, 100, 0.429, "success"), point("s1", 1, 100, 0.419, "success"),
                           point("s2", 2, 100, 0.424, "running"), point("s3", 3, 100, 0.424, "queued"),
                           point("s4", 4, 100, 0.424, "failed")]  # fmt: skip
    result = sweep(read_points([base]), "train.seed", "success")
    assert result["others"] == ["evaluate.scenarios"]  # n_jobs changes no number: not a setting
    assert sorted(n for names in result["points"].values() for n in names) == ["main", "s0", "s1"]
    lines = sweep_table(result).splitlines()
    assert lines[0] == "| train.seed | with | experiments | agnn |"
    assert "| 0 | evaluate.scenarios=100 | s0 | 0.429 |" in lines
    assert "| 0 | evaluate.scenarios=500 | main | 0.424 |" in lines
    assert not any(line.startswith("| all") for line in lines)  # no mean across settings
    from multinav.reporting.figures import sweep_curve

    with pytest.raises(ValueError, match="also differ in evaluate.scenarios"):
        sweep_curve(result, tmp_path / "x.png")
    seeds = sweep(read_points([{**base, "data": None}]), "evaluate.scenarios", "success")
    assert str(seeds["cells"][100]["agnn"]) == "0.424 ± 0.007 (2)"  # seeds pool: mean ± sd (n)
