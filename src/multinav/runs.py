"""A profile's run in a checkout of its own, ``runs/{profile}/``, so the committed run stays put.

The repository's root holds the committed run: its ``params.yaml``, ``dvc.lock``, ``reports/`` and
shipped models. ``make repro`` (``multinav checkout PROFILE``, then :func:`repro` there) runs a
profile in ``runs/{profile}/``, a git worktree that the repository ignores:

- it holds the current commit and the work tree's changes to tracked files (``git stash create``),
  with the profile applied to its ``params.yaml``;
- its DVC cache is the root's, and its MLflow runs go to the root's store
  (:func:`multinav.tracking.repository_root` looks through ``runs/``);
- the profile's ``params.yaml`` is committed there, on its detached HEAD (no branch moves), and
  ``make repro`` commits the run's results on top (``multinav repro --commit``): experiments
  run there (``dvc exp run``) compare against that run, their params diff is the keys they set;
- a second checkout brings it to the current commit and keeps its ``data/``, ``dvc.lock`` and the
  results it holds, so ``dvc repro`` there reruns only what the new commit changes.

``git -C runs/medium diff main --stat`` after ``make repro PROFILE=medium`` lists what the rerun
of the committed profile did not reproduce byte for byte.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from multinav.params import ConfigError
from multinav.profiles import apply_profile
from multinav.tracking import RUNS, pipeline_outputs


def _git(root: Path, *args: str) -> str:
    out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True)
    if out.returncode:
        raise ConfigError(f"git {' '.join(args)} failed in {root}: {out.stderr.strip() or out.stdout.strip()}")
    return out.stdout.strip()


def _common_dir(where: Path) -> Path:
    """The repository (``.git``) a checkout belongs to; a worktree's and its repository's are one."""
    return (where / _git(where, "rev-parse", "--git-common-dir")).resolve()


def checkout(profile: str, root: str | Path = ".") -> Path:
    """Create or update ``runs/{profile}`` in the repository at ``root``; returns its path.

    Raises ``ConfigError`` (before anything is written) for an unknown profile, a root that is not
    a git checkout with a ``dvc.yaml``, or a ``runs/{profile}`` that is not a worktree of it."""
    root = Path(root).resolve()
    if not (root / "dvc.yaml").is_file():
        raise ConfigError(f"{root} holds no dvc.yaml: run multinav checkout in the repository's root")
    if not (root / "profiles" / f"{profile}.yaml").is_file():
        known = sorted(p.stem for p in (root / "profiles").glob("*.yaml"))
        raise ConfigError(f"unknown profile {profile!r}; available: {', '.join(known) or 'none'}")
    rev = _git(root, "stash", "create") or _git(root, "rev-parse", "HEAD")
    path = root / RUNS / profile
    if (path / ".git").is_file():
        if _common_dir(path) != _common_dir(root):
            raise ConfigError(f"{path} is a checkout of another repository: move it away")
        lock = path / "dvc.lock"
        kept = lock.read_bytes() if lock.is_file() else None
        results = _tracked_outputs(path)
        _git(path, "checkout", "--quiet", "--detach", "--force", rev)
        if kept is not None:  # what was run there: dvc repro reruns only what the new commit changes
            lock.write_bytes(kept)
        for name, data in results.items():
            (path / name).parent.mkdir(parents=True, exist_ok=True)
            (path / name).write_bytes(data)
    elif path.exists() and any(path.iterdir()):
        raise ConfigError(f"{path} exists and is not a worktree of this repository: move it away")
    else:
        _git(root, "worktree", "prune")
        _git(root, "worktree", "add", "--quiet", "--detach", str(path), rev)
    subprocess.run([sys.executable, "-m", "dvc", "cache", "dir", "--local", str(root / ".dvc" / "cache")],
                   cwd=path, check=True, capture_output=True)  # fmt: skip
    apply_profile(profile, path / "params.yaml", path / "profiles")
    if _git(path, "status", "--porcelain", "--", "params.yaml"):
        commit(path, f"multinav checkout {profile}: {rev[:12]} with profiles/{profile}.yaml applied", "params.yaml")
    return path


def commit(path: Path, message: str, *names: str) -> None:
    """Commit ``names`` (every tracked file that changed, if none is named) in the checkout at
    ``path``, on its detached HEAD: no branch moves. Experiments run there (``dvc exp``) compare
    against this commit, the profile's params and, after ``make repro``, its run."""
    _git(path, "add", *(names or ("--update",)))
    _git(path, "-c", "user.name=multinav", "-c", "user.email=multinav@localhost", "commit", "--quiet",
         "--no-verify", "-m", message)  # fmt: skip


def _tracked_outputs(path: Path) -> dict[str, bytes]:
    """The files of the checkout at ``path`` that git tracks and its ``dvc.lock`` lists as stage
    outputs (metrics, reports, shipped weights), as they are: the run's results, which a checkout
    of another commit would replace with that commit's."""
    outs = sorted(pipeline_outputs(path) - {"dvc.lock"})
    tracked = _git(path, "ls-files", "--", *outs).splitlines() if outs else []
    return {name: (path / name).read_bytes() for name in tracked if (path / name).is_file()}


def _untracked_outputs(path: Path) -> list[str]:
    """The stage outputs in the checkout at ``path`` that git neither tracks nor ignores (the
    uncached metrics and reports of a stage the checkout's commit had not run)."""
    outs = sorted(o for o in pipeline_outputs(path) - {"dvc.lock"} if (path / o).exists())
    return _git(path, "ls-files", "--others", "--exclude-standard", "--", *outs).splitlines() if outs else []


TRAINING_COST = ("gain", "transformer", "agnn", "agnn_no_concat", "agnn_no_unet", "edgeconv", "mlp")
"""The trainings from the longest to the shortest (seconds per epoch on the default profile): among
the stages ready to run, :func:`repro` starts them first, in this order."""

ALONE = frozenset({"runtime"})
"""Stages that run with no other beside them: they time the machine (``runtime``'s per-step wall
times), and a neighbour on the same cores would slow what they measure."""


def _stream(stage: str, cmd: list[str], cwd: Path, lock: threading.Lock) -> tuple[int, float]:
    """Run ``cmd``, printing its output line by line prefixed with ``stage``; returns its status
    and the CPU seconds it and the processes it waited for took (user and system)."""
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    with proc.stdout:
        for line in proc.stdout:
            last = line.rstrip("\n").split("\r")[-1]  # a progress bar's last state only
            with lock:
                print(f"[{stage}] {last}", flush=True)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_utime + usage.ru_stime


def stage_graph(dot: str) -> dict[str, set[str]]:
    """Each stage of ``dvc dag --dot`` output with the stages it reads from."""
    graph: dict[str, set[str]] = {}
    for line in dot.splitlines():
        names = [part.strip().strip(";").strip().strip('"') for part in line.split("->")]
        if len(names) == 2:
            graph.setdefault(names[0], set())
            graph.setdefault(names[1], set()).add(names[0])
        elif line.strip().startswith('"'):
            graph.setdefault(names[0], set())
    return graph


def stages_to_run(graph: dict[str, set[str]], stale: set[str]) -> set[str]:
    """The stale stages and every stage downstream of one: what ``dvc repro`` may have to run
    (a downstream stage whose inputs come back the same bytes is skipped by DVC itself)."""
    downstream: dict[str, set[str]] = {name: set() for name in graph}
    for name, ups in graph.items():
        for up in ups:
            downstream[up].add(name)
    todo, frontier = set(), [name for name in stale if name in graph]
    while frontier:
        name = frontier.pop()
        if name not in todo:
            todo.add(name)
            frontier.extend(downstream[name])
    return todo


def _priority(stage: str, order: dict[str, int]) -> tuple[int, int]:
    """Trainings first, the longest first (:data:`TRAINING_COST`), then the pipeline's own order."""
    arch = stage.removeprefix("train@")
    rank = TRAINING_COST.index(arch) if stage.startswith("train@") and arch in TRAINING_COST else len(TRAINING_COST)
    return rank, order[stage]


def schedule(graph: dict[str, set[str]], todo: set[str], jobs: int,
             run: Callable[[str], int]) -> dict[str, int]:  # fmt: skip
    """Run each stage of ``todo`` with ``run`` once every stage of ``todo`` it reads from succeeded,
    ``jobs`` at a time, a stage of :data:`ALONE` with none beside it; returns each started stage's
    status. A failure starts nothing new; what runs finishes."""
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    order = {name: i for i, name in enumerate(graph)}
    waiting = set(todo)
    statuses: dict[str, int] = {}
    running: dict = {}
    with ThreadPoolExecutor(jobs) as pool:
        while waiting or running:
            done = statuses.keys()
            ready = [s for s in waiting if not (graph[s] & todo) - done] if not any(statuses.values()) else []
            for stage in sorted(ready, key=lambda s: _priority(s, order)):
                if len(running) >= jobs or ALONE & set(running.values()):
                    break
                if stage in ALONE and running:
                    continue  # it waits for a moment with no other stage running
                waiting.discard(stage)
                running[pool.submit(run, stage)] = stage
            if not running:
                break
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                statuses[running.pop(future)] = future.result()
    return statuses


def repro(path: str | Path = ".", jobs: int | None = None, commit_run: bool = False) -> int:
    """``dvc repro`` in the checkout at ``path``, ``jobs`` stages at a time (default: one per CPU);
    returns the exit status. With ``commit_run`` (a profile's checkout only) a run that succeeded is
    committed there (:func:`commit`), so that experiments compare against it.

    DVC runs one stage at a time, and a stage computes on one thread (:mod:`multinav.threads`), so
    on 2 cores half the machine would idle. Here the stages that ``dvc status`` finds stale, and
    everything downstream of them, each run with ``dvc repro --single-item`` as soon as the stages
    it reads from are done, in one of ``jobs`` lanes (DVC releases its lock while a stage's command
    runs; ``--wait-for-lock`` waits for the short moments it holds it). Every stage runs exactly as
    ``dvc repro`` alone would run it: the results are the same bytes."""
    path = Path(path).resolve()
    if commit_run and path.parent.name != RUNS:
        print(f"{path} is not a profile's checkout (runs/PROFILE): nothing there is committed by a run",
              file=sys.stderr)  # fmt: skip
        return 2
    dvc = [sys.executable, "-m", "dvc"]
    jobs = max(1, jobs or os.cpu_count() or 1)
    started = time.perf_counter()
    dag = subprocess.run([*dvc, "dag", "--dot"], cwd=path, capture_output=True, text=True)
    status = dag if dag.returncode else subprocess.run(
        [*dvc, "status", "--json"], cwd=path, capture_output=True, text=True)  # fmt: skip
    if status.returncode:
        print(status.stderr.strip() or status.stdout.strip(), file=sys.stderr)
        return status.returncode
    graph = stage_graph(dag.stdout)
    todo = stages_to_run(graph, set(json.loads(status.stdout or "{}")))
    if any(s.startswith("train@") for s in todo):
        _open_store(path)  # before two trainings at once would both create it
    lock, seconds, cpu = threading.Lock(), {}, {}

    def lane(stage: str) -> int:
        tic = time.perf_counter()
        # not --quiet: it silences the error line of a stage that fails, too
        code, cpu[stage] = _stream(stage, [*dvc, "--wait-for-lock", "repro", "--single-item", stage], path, lock)
        seconds[stage] = time.perf_counter() - tic
        return code

    statuses = schedule(graph, todo, jobs, lane)
    print(f"multinav repro: {len(statuses)} stages in {jobs} lanes, {_minutes(time.perf_counter() - started)}, "
          f"CPU {_minutes(sum(cpu.values()))}; the slowest, wall (CPU): "
          + ", ".join(f"{s} {_minutes(seconds[s])} ({_minutes(cpu[s])})"
                      for s in sorted(seconds, key=seconds.get, reverse=True)[:10])
          + "; CPU by stage: " + ", ".join(f"{name} {_minutes(t)}" for name, t in cpu_by_stage(cpu)))  # fmt: skip
    failed = [stage for stage, code in statuses.items() if code]
    if failed:
        print(f"failed: {', '.join(failed)} (their output above); nothing downstream of them ran", file=sys.stderr)
        return 1
    if commit_run:
        new = _untracked_outputs(path)  # a stage the commit had not run yet: its metrics, reports
        if new:
            _git(path, "add", "--", *new)  # staged: the status below lists them
        if _git(path, "status", "--porcelain", "--untracked-files=no"):
            commit(path, f"multinav repro: the run of profile {path.name}")
    return 0


def cpu_by_stage(cpu: dict[str, float]) -> list[tuple[str, float]]:
    """CPU seconds summed over the items of each stage (``train@gain`` counts under ``train``),
    the most first: where a profile's time goes, beyond its few slowest items."""
    total: dict[str, float] = {}
    for item, seconds in cpu.items():
        name = item.split("@")[0]
        total[name] = total.get(name, 0.0) + seconds
    return sorted(total.items(), key=lambda pair: pair[1], reverse=True)


def _minutes(seconds: float) -> str:
    """``seconds`` as "M min SS s", rounded to the second first (239.6 s is 4 min 00 s, not 3 min 60 s)."""
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest:02d} s"


def _open_store(path: Path) -> None:
    """Create the MLflow store and the trainings' experiment, from ``path``'s point of view."""
    import mlflow

    from multinav import tracking
    from multinav.training.run import EXPERIMENT

    here = Path.cwd()
    os.chdir(path)
    try:
        tracking.open_experiment(mlflow, EXPERIMENT)
    finally:
        os.chdir(here)
