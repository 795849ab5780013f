"""Evaluate a policy on a scenario table, combination by combination.

Scenarios are ordered by (vehicles, obstacles) and cut into batches of ``batch_size`` scenes; a
batch may straddle two combinations (mixed counts in one batch are fine for the simulator). After
each batch, every combination's share of it is trimmed to its real slots and scored, so the
collision checks never see a padded slot. A combination is yielded, with its episode table and
summary, as soon as its last scenario is done; memory stays bounded by one combination.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from multinav.evaluation.closed_loop import Policy, Rollouts, chunked, rollout
from multinav.evaluation.episodes import episodes_table
from multinav.evaluation.metrics import EpisodeMetrics, Tolerances, episode_metrics, summarize
from multinav.params import EvaluateParams
from multinav.world.batch import SceneBatch
from multinav.world.combinations import combination_counts
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import Scenario
from multinav.world.stopping import StopRule

ScenarioRow = tuple[str, int, Scenario]


def select_scenarios(
    rows: Sequence[ScenarioRow],
    combinations: Sequence[str] | None = None,
    per_combination: int | None = None,
) -> dict[str, list[ScenarioRow]]:
    """The scenarios to evaluate, grouped by combination key in (vehicles, obstacles) order.

    Keeps file order within a combination and takes its first ``per_combination``. Asking for a
    combination the table lacks, or for more scenarios than it holds, is an error.
    """
    groups: dict[str, list[ScenarioRow]] = defaultdict(list)
    for row in rows:
        groups[row[2].key].append(row)
    wanted = list(combinations) if combinations is not None else sorted(groups, key=combination_counts)
    missing = [k for k in wanted if k not in groups]
    if missing:
        raise ValueError(f"no test scenarios for combination(s) {', '.join(missing)}")
    if per_combination is not None:
        short = [f"{k} ({len(groups[k])})" for k in wanted if len(groups[k]) < per_combination]
        if short:
            raise ValueError(
                f"{per_combination} scenarios per combination requested, but only "
                f"{', '.join(short)} are in the table"
            )
    return {k: groups[k][:per_combination] for k in sorted(wanted, key=combination_counts)}


@dataclass(frozen=True)
class CombinationResult:
    key: str
    summary: dict
    episodes: pa.Table


def _restrict(r: Rollouts, rows: np.ndarray, n: int, m: int) -> Rollouts:
    """Episodes ``rows`` of ``r``, trimmed to their n vehicle and m obstacle slots."""
    scenes = r.scenes[rows].trimmed(n, m)
    return Rollouts(r.states[rows, :, :n], r.controls[rows, :, :n], r.steps[rows], r.stopped[rows], scenes)


def evaluate_policy(
    policy: Policy,
    rows: Sequence[ScenarioRow],
    cfg: EvaluateParams,
    model: BicycleModel,
    footprint: Footprint,
    independent_policy: Policy | None = None,
    progress: Callable[[int], None] | None = None,
) -> Iterator[CombinationResult]:
    """Run ``policy`` on the selected scenarios; yield one result per combination.

    ``independent_policy`` is the same controller with vehicle-vehicle edges removed, for step
    efficiency. It runs only where step efficiency can use it, on the episodes in which every
    vehicle of the joint run succeeded; with one vehicle there is no edge to remove, so those
    episodes reuse the joint run. ``progress(k)`` is called after every batch with the number of
    episodes it finished.

    Each policy call is split into ``cfg.chunk_scenes`` scenes (:class:`ChunkedPolicy`; stateful
    policies stay whole). With ``cfg.n_jobs`` other than 1 the batches run in joblib worker
    processes (each gets a pickled copy of the policies); they are collected in batch order, so the
    results are those of the sequential run. Batches are independent: nothing carries over.
    """
    groups = select_scenarios(rows, cfg.combinations, cfg.scenarios_per_combination)
    flat = [(key, row) for key, grp in groups.items() for row in grp]
    remaining = {key: len(grp) for key, grp in groups.items()}
    parts: dict[str, list] = defaultdict(list)
    policy = chunked(policy, cfg.chunk_scenes)
    if independent_policy is not None:
        independent_policy = chunked(independent_policy, cfg.chunk_scenes)
    batches = [flat[lo : lo + cfg.batch_size] for lo in range(0, len(flat), cfg.batch_size)]
    args = (policy, independent_policy, cfg, model, footprint)
    if cfg.n_jobs == 1 or len(batches) == 1:
        done = (_run_batch(chunk, *args) for chunk in batches)
    else:
        from joblib import Parallel, delayed, parallel_config

        # one BLAS/OpenMP thread per worker (torch reads it at import): identical to the sequential run
        with parallel_config(backend="loky", inner_max_num_threads=1):
            run = Parallel(n_jobs=cfg.n_jobs, return_as="generator", pre_dispatch="n_jobs")
        done = run(delayed(_run_batch)(chunk, *args) for chunk in batches)
    for chunk, shares in zip(batches, done):
        for key, count, part in shares:
            parts[key].append(part)
            remaining[key] -= count
            if remaining[key] == 0:
                yield _finish(key, parts.pop(key), independent_policy is not None)
        if progress is not None:
            progress(len(chunk))


def _run_batch(chunk, policy, independent_policy, cfg, model, footprint) -> list:
    """One batch of (key, row) pairs: per key, (key, episodes, (metrics, independent, table))."""
    stop, tol = StopRule.from_params(cfg), Tolerances.from_params(cfg)

    def score(r: Rollouts) -> EpisodeMetrics:
        return episode_metrics(r, footprint, tol, stop)

    keys = np.array([key for key, _ in chunk])
    joint = rollout(policy, SceneBatch.from_scenarios([r[2] for _, r in chunk]), model, cfg.max_steps, stop)
    scored = {}
    for key in dict.fromkeys(keys):
        idx = np.flatnonzero(keys == key)
        j = _restrict(joint, idx, *combination_counts(key))
        scored[key] = (idx, j, score(j))
    indep = {}
    if independent_policy is not None:
        indep = _independent_runs(independent_policy, chunk, scored, model, cfg, stop, score)
    out = []
    for key, (idx, j, jm) in scored.items():
        ind = indep.get(key)
        ids = [chunk[k][1][0] for k in idx]
        table = episodes_table(ids, j, jm, ind)
        out.append((key, len(idx), (jm, None if ind is None else (ind[0], ind[2]), table)))
    return out


def _independent_runs(policy, chunk, scored, model, cfg, stop, score) -> dict:
    """Per key: (rows within the key's share of the batch, their rollouts, their metrics)."""
    out, wanted = {}, []
    for key, (_, j, jm) in scored.items():
        rows = np.flatnonzero(jm.all_success)
        if combination_counts(key)[0] == 1:
            out[key] = (rows, j[rows], jm[rows])
        else:
            none = rows[:0]
            out[key] = (none, j[none], jm[none])
            wanted += [(key, r) for r in rows]
    if wanted:
        scenes = [chunk[scored[key][0][r]][1][2] for key, r in wanted]
        run = rollout(policy, SceneBatch.from_scenarios(scenes), model, cfg.max_steps, stop)
        owner = np.array([key for key, _ in wanted])
        for key in dict.fromkeys(owner):
            sel = np.flatnonzero(owner == key)
            i = _restrict(run, sel, *combination_counts(key))
            out[key] = (np.array([wanted[k][1] for k in sel]), i, score(i))
    return out


def _finish(key: str, done: list, with_independent: bool) -> CombinationResult:
    joint = EpisodeMetrics.concatenate([p[0] for p in done])
    independent = rows = None
    if with_independent:
        offsets = np.cumsum([0] + [len(p[0]) for p in done])
        independent = EpisodeMetrics.concatenate([p[1][1] for p in done])
        rows = np.concatenate([p[1][0] + off for p, off in zip(done, offsets)])
    table = pa.concat_tables([p[2] for p in done])
    return CombinationResult(key, summarize(joint, independent, rows), table)
