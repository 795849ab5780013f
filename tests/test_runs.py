"""A profile runs in its own checkout, runs/{profile}/, and leaves the committed run at the root as it
was; two runs of the same params on one machine give the same bytes, through the real ``dvc`` CLI."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from default_params import REPO, default_params_raw
from dvc_repo import git_dvc_repo, pipeline_project

from multinav.params import ConfigError
from multinav.runs import _untracked_outputs, checkout
from multinav.tracking import repository_root


def _outputs(lock_path):
    """Every output's hash in a dvc.lock: {stage: {path: md5}}."""
    stages = yaml.safe_load(lock_path.read_text())["stages"]
    return {name: {o["path"]: o["md5"] for o in stage.get("outs", [])} for name, stage in stages.items()}


def test_two_runs_of_the_same_params_give_the_same_bytes_for_every_output(tmp_path):
    locks = []
    for name in ("one", "two"):
        sh, dvc = pipeline_project(tmp_path / name)
        sh(dvc, "repro", "-q", "evaluate@mlp")
        locks.append(_outputs(tmp_path / name / "dvc.lock"))
    assert {"label", "train@mlp", "evaluate@mlp"} <= set(locks[0])
    assert locks[0] == locks[1]
    timing = tmp_path / "one" / "reports" / "timing" / "labels.json"
    assert timing.is_file()  # the wall times exist, outside every output
    assert not any("timing" in path for outs in locks[0].values() for path in outs)


@pytest.fixture
def repo(tmp_path):
    sh, _ = git_dvc_repo(tmp_path)
    for name in ("profiles",):
        shutil.copytree(REPO / name, tmp_path / name)
    shutil.copy(REPO / "dvc.yaml", tmp_path / "dvc.yaml")
    shutil.copy(REPO / ".gitignore", tmp_path / ".gitignore")
    raw = default_params_raw(tmp_path)
    raw["profile"] = "medium"
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "a committed run")
    return tmp_path, sh


def test_a_profile_runs_in_its_own_checkout_and_the_root_stays_clean(repo):
    root, sh = repo
    (root / "reports").mkdir()
    (root / "reports" / "headline.json").write_text('{"mlp": 0.4}')  # the committed run's result
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "its result")
    committed = (root / "params.yaml").read_bytes()
    path = checkout("default", root)
    assert path == root / "runs" / "default"
    assert (root / "params.yaml").read_bytes() == committed
    assert sh("git", "status", "--short") == ""  # the checkout is ignored
    assert yaml.safe_load((path / "params.yaml").read_text())["profile"] == "default"
    assert "dir = " + str(root / ".dvc" / "cache") in (path / ".dvc" / "config.local").read_text()
    assert repository_root(path / "pipeline") == root  # MLflow's store is the repository's
    assert repository_root(path / ".dvc" / "tmp" / "exps" / "tmpabc") == root

    # the profile's params are committed there, on a detached HEAD: experiments there compare against them
    head = sh("git", "rev-parse", "HEAD").strip()
    def there(*args):
        return subprocess.run(["git", *args], cwd=path, capture_output=True, text=True).stdout.strip()

    assert there("status", "--short") == "" and there("rev-parse", "HEAD~1") == head
    assert sh("git", "rev-parse", "HEAD").strip() == head and sh("git", "status", "--short") == ""

    # what a run there left: a lock listing one tracked output (a metrics file) and one in data/
    lock = {"schema": "2.0", "stages": {"evaluate@mlp": {"cmd": "x", "outs": [
        {"path": "reports/headline.json", "md5": "0", "size": 1}, {"path": "data/eval/mlp", "md5": "1", "size": 1}]}}}
    (path / "dvc.lock").write_text(yaml.safe_dump(lock))
    (path / "reports" / "headline.json").write_text('{"mlp": 0.9}')
    (path / "data").mkdir()
    (path / "data" / "kept").write_text("labels")
    (root / "dvc.yaml").write_text((root / "dvc.yaml").read_text() + "# changed, not committed\n")
    checkout("default", root)
    assert (path / "dvc.yaml").read_text().endswith("# changed, not committed\n")  # the work tree's change
    assert yaml.safe_load((path / "dvc.lock").read_text()) == lock
    assert (path / "reports" / "headline.json").read_text() == '{"mlp": 0.9}'  # the run's, not the root's
    assert (path / "data" / "kept").read_text() == "labels"
    assert yaml.safe_load((path / "params.yaml").read_text())["profile"] == "default"


def test_a_runs_commit_takes_the_outputs_of_stages_its_commit_had_not_run(tmp_path):
    sh, _ = git_dvc_repo(tmp_path)
    (tmp_path / ".gitignore").write_text("/data\n")
    lock = {"schema": "2.0", "stages": {"s": {"cmd": "x", "outs": [
        {"path": p, "md5": "0", "size": 1} for p in ("reports/old.json", "reports/curve", "data/cached")]}}}
    (tmp_path / "dvc.lock").write_text(yaml.safe_dump(lock))
    (tmp_path / "reports" / "curve").mkdir(parents=True)
    (tmp_path / "reports" / "old.json").write_text("{}")
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "a run")
    (tmp_path / "reports" / "curve" / "agnn.json").write_text("{}")  # a stage new to this commit
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "cached").write_text("in the DVC cache")  # ignored: not git's
    (tmp_path / "notes.txt").write_text("not an output")
    assert _untracked_outputs(tmp_path) == ["reports/curve/agnn.json"]


def test_a_bad_profile_or_a_foreign_folder_stops_before_anything_is_written(repo):
    root, _ = repo
    with pytest.raises(ConfigError, match="unknown profile 'huge'; available: default, medium, paper"):
        checkout("huge", root)
    assert not (root / "runs").exists()
    (root / "runs" / "paper").mkdir(parents=True)
    (root / "runs" / "paper" / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="is not a worktree of this repository: move it away"):
        checkout("paper", root)
    assert (root / "runs" / "paper" / "notes.txt").read_text() == "mine"


def test_make_repro_names_the_checkout_it_runs_in():
    recipe = subprocess.run(["make", "-n", "repro", "PROFILE=medium"], cwd=REPO, capture_output=True, text=True)
    lines = recipe.stdout.splitlines()
    assert any(line.endswith("multinav checkout medium") for line in lines), recipe.stdout
    assert any(line.startswith("cd runs/medium && ") and line.endswith("multinav repro --commit") for line in lines)


def _stage(name, deps, out):
    """A stage that logs its start and end times (s) to times/{name} and writes ``out``."""
    script = (f"import time; t = time.time(); time.sleep(2); open('{out}', 'w').write('{name}'); "
              f"open('times/{name}', 'w').write(f'{{t}} {{time.time()}}'); print('done: {name}')")  # fmt: skip
    return {"cmd": f'python -c "{script}"', "deps": deps, "outs": [out]}


def test_multinav_repro_runs_the_trainings_side_by_side_and_leaves_the_pipeline_up_to_date(tmp_path):
    sh, dvc = git_dvc_repo(tmp_path)
    (tmp_path / "times").mkdir()
    stages = {"label": _stage("label", [], "labels.txt")}
    for arch in ("agnn", "gain", "mlp"):
        stages[f"train@{arch}"] = _stage(arch, ["labels.txt"], f"{arch}.txt")
    stages["report"] = _stage("report", ["agnn.txt", "gain.txt", "mlp.txt"], "report.txt")
    # a foreach group as in the pipeline: train@{arch}
    group = {"foreach": ["agnn", "gain", "mlp"], "do": {
        "cmd": stages["train@agnn"]["cmd"].replace("agnn", "${item}"), "deps": ["labels.txt"], "outs": ["${item}.txt"]}}
    dvc_yaml = {"stages": {"label": stages["label"], "train": group, "report": stages["report"]}}
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump(dvc_yaml, sort_keys=False))
    (tmp_path / ".gitignore").write_text("times/\nmlflow.db\nmlruns/\n")
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "a pipeline of three trainings")

    out = sh(sys.executable, "-m", "multinav", "repro", "--jobs", "2")
    assert "[train@gain] done: gain" in out and "[train@agnn] done: agnn" in out  # each lane's lines, named
    t = r"\d+ min \d\d s"  # a time; how long depends on the machine's load
    assert re.search(rf"multinav repro: 5 stages in 2 lanes, {t}, CPU {t}; the slowest, wall \(CPU\): \S+ {t} "
                     rf"\({t}\), .*; CPU by stage: train {t}, ", out), out
    spans = {p.name: tuple(map(float, p.read_text().split())) for p in (tmp_path / "times").iterdir()}
    assert set(spans) == {"label", "agnn", "gain", "mlp", "report"}
    (a0, a1), (g0, g1) = spans["agnn"], spans["gain"]
    assert a0 < g1 and g0 < a1  # two trainings at once
    trained = [end for name, (_, end) in spans.items() if name != "report"]
    assert spans["label"][1] <= min(a0, g0) and spans["report"][0] >= max(trained)
    assert "Data and pipelines are up to date" in sh(dvc, "status")


def test_a_failed_training_stops_multinav_repro_before_the_stages_after_it(tmp_path):
    sh, dvc = git_dvc_repo(tmp_path)
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": {
        "label": {"cmd": "echo labels > labels.txt", "outs": ["labels.txt"]},
        "train": {"foreach": ["agnn", "mlp"], "do": {"cmd": "python -c \"import sys; sys.exit('${item}' == 'mlp')\" "
                  "&& echo ${item} > ${item}.txt", "deps": ["labels.txt"], "outs": ["${item}.txt"]}},
        "report": {"cmd": "cat agnn.txt mlp.txt > report.txt", "deps": ["agnn.txt", "mlp.txt"], "outs": ["report.txt"]},
    }}))  # fmt: skip
    (tmp_path / ".gitignore").write_text("mlflow.db\nmlruns/\n")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    failed = subprocess.run([sys.executable, "-m", "multinav", "repro", "--jobs", "2"], cwd=tmp_path,
                            capture_output=True, text=True, env=env)  # fmt: skip
    assert failed.returncode == 1
    assert "failed: train@mlp" in failed.stderr
    refused = subprocess.run([sys.executable, "-m", "multinav", "repro", "--commit"], cwd=tmp_path,
                             capture_output=True, text=True, env=env)  # fmt: skip
    assert refused.returncode == 2 and "is not a profile's checkout (runs/PROFILE)" in refused.stderr
    assert (tmp_path / "agnn.txt").is_file() and not (tmp_path / "report.txt").exists()


def test_a_stage_time_rounds_to_the_second_before_it_splits_into_minutes():
    from multinav.runs import _minutes

    assert [_minutes(t) for t in (239.6, 59.4, 0.0, 3725.5)] == ["4 min 00 s", "0 min 59 s", "0 min 00 s",
                                                                 "62 min 06 s"]  # fmt: skip


def test_the_cpu_of_a_stage_sums_its_items_and_the_costliest_stage_comes_first():
    from multinav.runs import cpu_by_stage

    cpu = {"label": 395.0, "train@gain": 268.0, "train@mlp": 44.0, "scale@agnn": 30.0, "scale_reference@original": 55.0}
    assert cpu_by_stage(cpu) == [("label", 395.0), ("train", 312.0), ("scale_reference", 55.0), ("scale", 30.0)]
