"""The ``label`` stage's engine: expert trajectories for every training scenario, in shards.

Each job is one trajectory, a pure function of (scenario, scenario seed, params): its noise comes
from :func:`~multinav.expert.rollout.trajectory_rng`, so which worker runs it, and when, changes
nothing. Jobs go to joblib (loky processes, ``label.n_jobs``) or to an existing Dask cluster
(``label.backend: dask``); results come back in any order and the parent writes a shard as soon as
its last trajectory arrives (:mod:`multinav.data.labels`). A killed run loses only the shards in
flight; a rerun skips every complete shard.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from tqdm import tqdm

from multinav.data.labels import (
    ShardPlan,
    label_files,
    plan_shards,
    read_receipt,
    summarise,
    timing_summary,
    write_shard,
)
from multinav.data.scenario_sets import read_scenarios
from multinav.data.trajectories import ExpertTrajectory
from multinav.expert.rollout import rollout_expert, trajectory_rng
from multinav.expert.solvers import control_box, solver_from_params, solver_modules
from multinav.expert.statuses import FAILURE_STATUSES
from multinav.files import write_json
from multinav.params import IPOPT_SOLVERS, SLSQP_SOLVERS, ExpertParams, Params
from multinav.provenance import code_fingerprint
from multinav.threads import single_thread, worker_count
from multinav.world.scenarios import Scenario


def label_settings(params: Params) -> dict:
    """Everything besides the scenarios that determines the labels (the shards' fingerprint):
    of the solver options, only those the chosen solver reads, so changing another solver's
    option leaves every shard complete; and the code that labels (docstrings aside)."""
    label = params.label.model_dump(
        mode="json", exclude={"n_jobs", "backend", "scheduler_address", "trajectories_per_shard"}
        | ({"keep_every"} if params.label.keep_every == 1 else set())  # every state: as before the key
    )
    solver = params.expert.solver
    unread = ({"ipopt"} if solver not in IPOPT_SOLVERS else set()) | (
        {"tol", "maxiter"} if solver not in SLSQP_SOLVERS else set()
    ) | ({"scope", "local"} if params.expert.scope == "scene" else set()) | (
        {"policy"} if solver != "policy" else set()
    )
    settings = {
        "world": params.world.model_dump(mode="json"),
        "expert": params.expert.model_dump(mode="json", exclude=unread),  # the chosen solver's keys
        "label": label,
        "shard_size": params.label.trajectories_per_shard,
        "code": code_fingerprint(label_modules(params.expert)),
    }
    if solver == "policy":  # the controller's weights, not the path they are read from
        from multinav.expert.controller import policy_file
        from multinav.models.checkpoint import sha256

        settings["expert"]["policy"] = sha256(policy_file(params.expert.policy))
    return settings


def label_modules(expert: ExpertParams) -> tuple[str, ...]:
    """The entry modules of labelling with ``expert`` (:func:`multinav.provenance.code_fingerprint`)."""
    return ("multinav.expert.labeling", *solver_modules(expert))


def check_label_params(params: Params) -> None:
    """Fail before any work on settings the schema cannot see (the solver's availability)."""
    control_box(params.expert, params.world)  # raises on an empty or unsafe box
    if params.expert.solver == "policy":
        from multinav.expert.controller import policy_file

        policy_file(params.expert.policy)  # raises naming expert.policy
    if params.expert.solver in ("ipopt", "best"):
        try:
            import casadi  # noqa: F401
        except ImportError as exc:  # pragma: no cover - casadi is a hard dependency
            raise ValueError(f"expert.solver {params.expert.solver!r} needs casadi: {exc}") from exc


def label_one(params: Params, scenario_id: str, seed: int, scenario: Scenario) -> ExpertTrajectory:
    """One expert trajectory (runs in a worker).

    BLAS and torch are held to one thread (:func:`multinav.threads.single_thread`): a
    multi-threaded sum runs in another order, and the last bits of a solve or of a policy's control
    would then depend on the worker's thread count; the workers would also crowd each other's cores.
    """
    solver = _cached_solver(params)  # first: it may import torch, which single_thread then holds too
    with single_thread():
        rng = trajectory_rng(params.label.seed, seed)
        run = rollout_expert(scenario, solver, params.expert.horizon, params.label, rng, scenario_id)
        return run.every(params.label.keep_every)


_SOLVERS: dict[str, object] = {}


def _cached_solver(params: Params):
    """One solver per worker process and settings (IPOPT builds its NLP once per shape)."""
    key = json.dumps([params.expert.model_dump(mode="json"), params.world.model_dump(mode="json")])
    if key not in _SOLVERS:
        _SOLVERS[key] = solver_from_params(params.expert, params.world)
    return _SOLVERS[key]


def run_joblib(fn: Callable, jobs: list[tuple], n_jobs: int) -> Iterator:
    """``((tag, position), fn(*job[2:]))`` for every job, in completion order, on ``n_jobs`` loky
    processes (in order, in this process, when ``n_jobs`` is 1)."""
    from joblib import Parallel, delayed

    if n_jobs == 1:
        for job in jobs:
            yield job[:2], fn(*job[2:])
        return
    parallel = Parallel(n_jobs=n_jobs, return_as="generator_unordered", batch_size=1)
    yield from parallel(delayed(_tagged)(fn, job) for job in jobs)


def _tagged(fn: Callable, job: tuple):
    return job[:2], fn(*job[2:])


def _run_dask(fn: Callable, jobs: list[tuple], address: str, entries: tuple[str, ...]) -> Iterator:
    """As :func:`run_joblib` on a Dask cluster, once every worker has shown that it runs the
    labelling code of this checkout (``entries``' fingerprint): a receipt vouches for the code."""
    from distributed import Client, as_completed

    with Client(address, set_as_default=False) as client:
        ours = code_fingerprint(entries)
        theirs = client.run(_worker_code, entries)
        other = sorted(worker for worker, code in theirs.items() if code != ours)
        if other:
            raise LabelingError(f"label: Dask workers {', '.join(other)} run other labelling code than this "
                                f"checkout; install it on them (pip install -e .) and rerun")  # fmt: skip
        futures = [client.submit(_tagged, fn, job, pure=False) for job in jobs]
        for future in as_completed(futures, loop=client.loop):
            yield future.result()


def _worker_code(entries: tuple[str, ...]) -> str:
    from multinav.provenance import code_fingerprint as worker_fingerprint

    return worker_fingerprint(entries)


class LabelingError(RuntimeError):
    """The expert failed too often: its labels are not written."""


def run_labeling(
    params: Params,
    scenarios_path: Path,
    out_dir: Path,
    progress: bool = True,
    timing_path: Path | None = None,
) -> dict:
    """Label every training scenario into ``out_dir``; returns (and writes) the summary, and the
    solver's timing summary to ``timing_path`` when given."""
    check_label_params(params)
    scenarios = read_scenarios(scenarios_path)
    if not scenarios:
        raise ValueError(f"{scenarios_path}: no training scenarios")
    out_dir.mkdir(parents=True, exist_ok=True)
    plans = plan_shards(scenarios, params.label.trajectories_per_shard, label_settings(params))
    _remove_foreign(out_dir, plans)

    receipts: dict[str, dict] = {}
    todo: list[ShardPlan] = []
    for plan in plans:
        receipt = read_receipt(out_dir, plan)
        if receipt is None:
            todo.append(plan)
        else:
            receipts[plan.name] = receipt
    n_jobs = worker_count(params.label.n_jobs)
    done_before = sum(len(p.scenarios) for p in plans) - sum(len(p.scenarios) for p in todo)
    if done_before:
        print(f"label: {len(receipts)} complete shards kept ({done_before} trajectories), {len(todo)} to do")

    jobs = [
        (plan.name, pos, params, sid, int(seed), scenario)
        for plan in todo
        for pos, (sid, seed, scenario) in enumerate(plan.scenarios)
    ]
    started = time.perf_counter()
    if jobs:
        _execute(params, todo, jobs, n_jobs, out_dir, receipts, progress)
        rate = sum(len(p.scenarios) for p in todo) / (time.perf_counter() - started)
        print(f"label: {len(jobs)} trajectories in this run, {3600 * rate:.0f} per hour on {n_jobs} workers")
    kept = [receipts[p.name] for p in plans]
    summary = summarise(kept, params.expert.solver)
    write_json(out_dir / "summary.json", summary)
    if timing_path is not None:
        timing_path.parent.mkdir(parents=True, exist_ok=True)
        write_json(timing_path, timing_summary(out_dir, kept, [p.name for p in plans], n_jobs))
    return summary


def _execute(params, todo, jobs, n_jobs, out_dir, receipts, progress) -> None:
    plans = {p.name: p for p in todo}
    pending: dict[str, dict[int, ExpertTrajectory]] = {name: {} for name in plans}
    if params.label.backend == "dask":
        results: Iterable = _run_dask(label_one, jobs, params.label.scheduler_address, label_modules(params.expert))
    else:
        results = run_joblib(label_one, jobs, n_jobs)
    bar = tqdm(total=len(jobs), desc="label", unit="traj", disable=not progress)
    samples = 0
    try:
        for (name, pos), trajectory in results:
            pending[name][pos] = trajectory
            samples += trajectory.n_samples
            bar.update(1)
            bar.set_postfix(samples=samples, shards=len(receipts))
            plan = plans[name]
            if len(pending[name]) == len(plan.scenarios):
                done = pending.pop(name)
                trajectories = [done[i] for i in range(len(done))]
                _check_failures(name, trajectories, params.label.max_failure_share)
                receipts[name] = write_shard(out_dir, plan, trajectories)
    finally:
        bar.close()


def _check_failures(name: str, trajectories: list[ExpertTrajectory], limit: float) -> None:
    """Refuse a shard whose share of failed solves exceeds ``limit`` (nothing of it is written)."""
    statuses = [status for t in trajectories for status in t.status]
    failed = sum(status in FAILURE_STATUSES for status in statuses)
    share = failed / max(len(statuses), 1)
    if share > limit:
        example = next((m for t in trajectories for m in t.messages), "no message")
        raise LabelingError(
            f"label: shard {name}: {failed} of {len(statuses)} solves failed ({share:.1%}), above "
            f"label.max_failure_share = {limit:.1%}; shards already complete are kept. First "
            f"failure: {example}")


def _remove_foreign(out_dir: Path, plans: list[ShardPlan]) -> None:
    """Delete shard files that no current plan names (another profile's), stale receipts (other
    params: their shard is recomputed) and temporary files of a killed run."""
    wanted = {p.parquet for p in plans} | {p.receipt for p in plans}
    foreign = [p for p in [*label_files(out_dir), *out_dir.glob("v*_o*-*.json")] if p.name not in wanted]
    if foreign:
        print(f"label: removing {len(foreign)} files of shards the current params do not name")
    for path in foreign:
        path.unlink()
    for path in out_dir.glob(".*.tmp"):
        path.unlink()
    for plan in plans:
        if (out_dir / plan.receipt).exists() and read_receipt(out_dir, plan) is None:
            (out_dir / plan.receipt).unlink()


