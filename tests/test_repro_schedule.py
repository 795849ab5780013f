"""`multinav repro`'s lanes: which stages it runs, and in what order (runs.stage_graph,
runs.stages_to_run, runs.schedule), against hand-built graphs."""

from __future__ import annotations

import threading
import time

from multinav.runs import schedule, stage_graph, stages_to_run

DOT = """strict digraph {
"validate";
"sample";
"label";
"train@mlp";
"train@gain";
"evaluate@mlp";
"evaluate@gain";
"runtime";
"report";
"validate" -> "sample";
"sample" -> "label";
"label" -> "train@mlp";
"label" -> "train@gain";
"train@mlp" -> "evaluate@mlp";
"train@gain" -> "evaluate@gain";
"train@mlp" -> "runtime";
"train@gain" -> "runtime";
"evaluate@mlp" -> "report";
"evaluate@gain" -> "report";
"runtime" -> "report";
}
"""


def test_stage_graph_reads_every_stage_and_its_upstream():
    graph = stage_graph(DOT)
    assert list(graph)[:3] == ["validate", "sample", "label"]
    assert graph["validate"] == set()
    assert graph["runtime"] == {"train@mlp", "train@gain"}
    assert graph["report"] == {"evaluate@mlp", "evaluate@gain", "runtime"}
    assert len(graph) == 9


def test_stale_stage_brings_everything_downstream_and_nothing_upstream():
    graph = stage_graph(DOT)
    assert stages_to_run(graph, {"train@mlp"}) == {"train@mlp", "evaluate@mlp", "runtime", "report"}
    assert stages_to_run(graph, {"report"}) == {"report"}
    assert stages_to_run(graph, set()) == set()
    assert stages_to_run(graph, {"validate"}) == set(graph)
    assert stages_to_run(graph, {"not-a-stage"}) == set()  # dvc status of a .dvc file, say


class Recorder:
    """A stand-in for a lane's `dvc repro --single-item`: records when each stage starts and ends."""

    def __init__(self, fail: frozenset[str] = frozenset()):
        self.events: list[tuple[str, str]] = []
        self.lock = threading.Lock()
        self.fail = fail

    def __call__(self, stage: str) -> int:
        with self.lock:
            self.events.append(("start", stage))
        time.sleep(0.02)
        with self.lock:
            self.events.append(("end", stage))
        return 1 if stage in self.fail else 0

    def running_at_starts(self) -> dict[str, set[str]]:
        """For each stage, the stages running when it started."""
        running: set[str] = set()
        beside = {}
        for kind, stage in self.events:
            if kind == "start":
                beside[stage] = set(running)
                running.add(stage)
            else:
                running.discard(stage)
        return beside


def test_schedule_respects_dependencies_lanes_and_the_stage_that_runs_alone():
    graph = stage_graph(DOT)
    rec = Recorder()
    statuses = schedule(graph, set(graph), 2, rec)
    assert statuses == dict.fromkeys(graph, 0)
    ended: set[str] = set()
    for kind, stage in rec.events:
        if kind == "start":
            assert graph[stage] <= ended, f"{stage} started before {graph[stage] - ended}"
        else:
            ended.add(stage)
    beside = rec.running_at_starts()
    assert max(len(b) for b in beside.values()) == 1  # two lanes, and both were used
    assert beside["runtime"] == set()
    assert all("runtime" not in b for b in beside.values())
    # the longest training (TRAINING_COST) starts first
    assert [s for k, s in rec.events if k == "start" and s.startswith("train@")] == ["train@gain", "train@mlp"]


def test_schedule_starts_nothing_after_a_failure_and_lets_the_running_finish():
    graph = stage_graph(DOT)
    rec = Recorder(fail=frozenset({"train@gain"}))
    statuses = schedule(graph, set(graph), 2, rec)
    assert statuses["train@gain"] == 1
    assert statuses["train@mlp"] == 0  # it ran beside the failing one
    assert {"evaluate@gain", "runtime", "report"}.isdisjoint(statuses)
    assert [k for k, _ in rec.events].count("start") == [k for k, _ in rec.events].count("end")


def test_schedule_with_one_lane_runs_stages_one_by_one_in_a_valid_order():
    graph = stage_graph(DOT)
    rec = Recorder()
    schedule(graph, {"train@mlp", "evaluate@mlp", "runtime", "report"}, 1, rec)
    starts = [s for k, s in rec.events if k == "start"]
    assert starts == ["train@mlp", "evaluate@mlp", "runtime", "report"]
    assert all(not b for b in rec.running_at_starts().values())


def test_repro_runs_independent_stages_and_shows_why_one_failed(tmp_path, capfd):
    """The real `dvc` CLI: a failing stage's error line reaches the output, its neighbour runs,
    and what reads from the failed stage does not."""
    from dvc_repo import git_dvc_repo

    from multinav.runs import repro

    root = tmp_path / "repo"
    root.mkdir()
    sh, dvc = git_dvc_repo(root)
    (root / "dvc.yaml").write_text(
        "stages:\n"
        "  good:\n    cmd: echo ok > good.txt\n    outs: [good.txt]\n"
        "  bad:\n    cmd: cat no-such-input > bad.txt\n    outs: [bad.txt]\n"
        "  after:\n    cmd: cp bad.txt after.txt\n    deps: [bad.txt]\n    outs: [after.txt]\n"
    )
    sh("git", "add", "-A")
    sh("git", "commit", "-qm", "stages")
    assert repro(root, jobs=2) == 1
    out, err = capfd.readouterr()
    assert "[bad] ERROR: failed to reproduce 'bad'" in out
    assert "failed: bad" in err
    assert (root / "good.txt").read_text() == "ok\n"
    assert not (root / "after.txt").exists()
