"""Collision mining: expert labels for the states in which a learnt controller collides.

The expert's own trajectories keep their distance from every obstacle and vehicle, so a controller
trained on them sees few states on a collision course, and none of the ones it drives itself into.
Mining closes that loop (the data-aggregation idea of DAgger, restricted to collisions, as in the
authors' follow-up work on collision mining):

1. run the learnt controller in closed loop on fresh scenarios drawn like the training ones
   (split ``mine``: the training placement, a seed stream of its own);
2. in every episode with a contact, take the scene ``before`` steps ahead of its first contact
   (velocities included) as a new start;
3. run the expert from each start for a few steps, exactly as the ``label`` stage does, but
   without state noise (the learner's own states are the perturbation);
4. add those samples to the training split (:func:`multinav.training.run.run_training`, ``extra``).

This is a deviation from the paper, which trains on the expert's trajectories only. The stage
``mine@{arch}`` (:func:`mine_rounds`) runs ``mine.rounds`` rounds; round r mines with the model
trained on the labels and the samples of rounds 1..r-1, and ``train@{arch}`` trains on the labels
and every round's samples when ``mine.enabled`` (:func:`multinav.training.mined.mined_samples`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from multinav.data.scenario_sets import draw_split
from multinav.data.trajectories import ExpertTrajectory
from multinav.evaluation.closed_loop import Policy, Rollouts, chunked, rollout
from multinav.evaluation.metrics import collision_flags
from multinav.files import atomic_write, write_json
from multinav.params import Combination, Params
from multinav.threads import worker_count
from multinav.training.dataset import ImitationSet
from multinav.training.mined import SUMMARY, combined_hash, mined_set, write_unmined
from multinav.world.batch import SceneBatch
from multinav.world.combinations import combination_counts
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import Scenario
from multinav.world.stopping import StopRule


def first_contact_steps(rollouts: Rollouts, footprint: Footprint) -> np.ndarray:
    """(E,) the index of the first state at which a vehicle touches another vehicle or an
    obstacle; -1 for an episode without contact."""
    pair_flags, disc_flags, _, _ = collision_flags(rollouts, footprint)
    contact = pair_flags.any(2) | disc_flags.any((2, 3))  # (E, T + 1)
    return np.where(contact.any(1), contact.argmax(1), -1)


def mining_starts(
    rollouts: Rollouts, footprint: Footprint, before: int
) -> list[tuple[int, int, Scenario]]:
    """``(episode, step, scenario)`` for every episode with a contact: the scene at
    ``step = max(0, first contact - before)``, with the episode's targets and obstacles."""
    if before < 0:
        raise ValueError(f"before must be at least 0 steps, got {before}")
    first = first_contact_steps(rollouts, footprint)
    scenes = rollouts.scenes
    starts = []
    for e in np.flatnonzero(first >= 0):
        step = max(0, int(first[e]) - before)
        n, m = int(scenes.vehicle_mask[e].sum()), int(scenes.obstacle_mask[e].sum())
        scenario = Scenario(
            starts=rollouts.states[e, step, :n].copy(),
            targets=scenes.targets[e, :n].copy(),
            obstacles=scenes.obstacles[e, :m].copy(),
        )
        starts.append((int(e), step, scenario))
    return starts


def mining_scenarios(params: Params, per_combination: int, round_: int) -> list[tuple[str, int, Scenario]]:
    """Fresh scenarios of every mined combination (``mine.combinations``, default the training
    ones), ``per_combination`` each, in the layout of ``mine.arena``, for round ``round_`` (round r
    draws indices r * per_combination onwards, so rounds never share a scenario)."""
    if per_combination < 1:
        raise ValueError(f"per_combination must be at least 1, got {per_combination}")
    cfg = params.sample
    rows = []
    for key in mined_combinations(params):
        vehicles, obstacles = combination_counts(key)
        combo = Combination(vehicles=vehicles, obstacles=obstacles, scenarios=per_combination)
        rows += draw_split("mine", [combo], cfg.seed, params.mine_layout(vehicles), cfg.collision_mode,
                           first=round_ * per_combination)  # fmt: skip
    return rows


def mined_combinations(params: Params) -> list[str]:
    """The combinations mined: ``mine.combinations``, or the training ones."""
    return params.mine.combinations or [c.key for c in params.sample.train]


def mining_max_steps(params: Params, vehicles: int) -> int:
    """The step budget of a mined episode: ``evaluate.max_steps``, or the scale arena's."""
    arena = params.mine_arena()
    return params.evaluate.max_steps if arena is None else arena.max_steps(vehicles)


def run_policy(policy: Policy, scenarios: Sequence[Scenario], params: Params) -> list[Rollouts]:
    """``policy`` in closed loop on ``scenarios`` as the evaluation runs it (the step budget of
    :func:`mining_max_steps`), one batch of ``evaluate.batch_size`` scenes (of one combination,
    so no padding) at a time."""
    cfg = params.evaluate
    model = BicycleModel.from_params(params.world)
    stop = StopRule.from_params(cfg)
    policy = chunked(policy, cfg.chunk_scenes)
    groups: dict[tuple[int, int], list[Scenario]] = {}
    for s in scenarios:
        groups.setdefault((s.n_vehicles, s.n_obstacles), []).append(s)
    out = []
    for (vehicles, _), group in groups.items():
        for lo in range(0, len(group), cfg.batch_size):
            batch = SceneBatch.from_scenarios(group[lo : lo + cfg.batch_size])
            out.append(rollout(policy, batch, model, mining_max_steps(params, vehicles), stop))
    return out


def mined_label_params(params: Params, steps: int) -> Params:
    """``params`` with the expert's runs cut to ``steps`` and its state noise off."""
    label = params.label.model_copy(
        update={"steps": steps, "noise": params.label.noise.model_copy(update={"enabled": False})}
    )
    return params.model_copy(update={"label": label})


def label_starts(
    params: Params, starts: Sequence[tuple[str, Scenario]], steps: int, n_jobs: int, progress: bool = False
) -> list[ExpertTrajectory]:
    """The expert's closed-loop run of ``steps`` steps from each ``(id, scenario)``, in order,
    on ``n_jobs`` worker processes (the label stage's engine); ``mine.expert`` overrides the
    expert."""
    from tqdm import tqdm

    from multinav.expert.labeling import label_one, run_joblib

    mined = mined_label_params(params, steps).model_copy(update={"expert": params.mine_expert()})
    jobs = [(i, 0, mined, sid, 0, scenario) for i, (sid, scenario) in enumerate(starts)]
    results = tqdm(run_joblib(label_one, jobs, n_jobs), total=len(jobs), desc="expert", unit="traj",
                   disable=not progress)  # fmt: skip
    done = {tag[0]: traj for tag, traj in results}
    return [done[i] for i in range(len(jobs))]


MINE_EXPERIMENT = "multinav-mine"
EPISODE_KEYS = ("max_steps", "stop_window", "stop_tolerance")
"""The ``evaluate`` keys that shape a mined episode (``batch_size`` and ``chunk_scenes`` change
only how the scenes are stepped; the test set, the workers and step efficiency not at all)."""


def mining_settings(params: Params, arch: str) -> dict:
    """What the mined samples of ``arch`` depend on, code included; a change starts the rounds afresh."""
    from multinav.expert.labeling import label_modules
    from multinav.models.registry import member_modules
    from multinav.provenance import code_fingerprint
    from multinav.training.run import TRAINING_MODULES

    mine = params.mine.model_dump(mode="json", exclude={"enabled", "architectures", "n_jobs"})
    blocks = {name: getattr(params, name).model_dump(mode="json") for name in ("world", "expert", "train")}
    sample, evaluate = params.sample, params.evaluate
    blocks["sample"] = {"seed": sample.seed, "collision_mode": sample.collision_mode,
                        "layout": sample.layout.model_dump(mode="json"),
                        "train": [c.model_dump(mode="json") for c in sample.train]}  # fmt: skip
    blocks["evaluate"] = {key: getattr(evaluate, key) for key in EPISODE_KEYS}
    counts = {combination_counts(key)[0] for key in mined_combinations(params)}
    blocks["scenes"] = {f"{n} vehicles": {"layout": params.mine_layout(n).model_dump(mode="json"),
                                          "max_steps": mining_max_steps(params, n)}
                        for n in sorted(counts)}  # the arena rules' output  # fmt: skip
    label = params.label.model_dump(mode="json", exclude={"n_jobs", "backend", "scheduler_address"})
    code = code_fingerprint((__name__, "multinav.evaluation.controllers", *label_modules(params.mine_expert()),
                             *TRAINING_MODULES, *member_modules(arch)))  # fmt: skip
    return {"arch": arch, "mine": mine, "model": params.model_for(arch).model_dump(mode="json"),
            "label": label, **blocks, "code": code}  # fmt: skip


def mine_rounds(arch: str, params: Params, data: ImitationSet, data_hash: str, out_dir: str | Path,
                log=print) -> dict:  # fmt: skip
    """The ``mine@{arch}`` stage: ``mine.rounds`` rounds into ``out_dir``, each finished step kept
    (``r{k}/model/`` the model round k + 1 mines with, ``r{k}/samples.parquet`` and
    ``r{k}/stats.json`` what round k found), then ``summary.json``. Settings other than the
    folder's start it afresh. Returns the summary."""
    import shutil

    from multinav.evaluation.controllers import load_controller
    from multinav.training.run import run_training

    out_dir = Path(out_dir)
    cfg = params.mine
    bounds = (params.world.pedal_max, params.world.steer_max)
    settings = mining_settings(params, arch)
    if not (cfg.enabled and arch in cfg.architectures):
        return write_unmined(out_dir)
    stamp = out_dir / "settings.json"
    if out_dir.exists() and (not stamp.is_file() or json.loads(stamp.read_text()) != settings):
        log(f"mine {arch}: {out_dir} holds other settings; starting afresh")
        shutil.rmtree(out_dir)
    write_json(stamp, settings)
    rounds = []
    for r in range(1, cfg.rounds + 1):
        model_dir = out_dir / f"r{r - 1}" / "model"
        extra, mined_hash = mined_set([out_dir / e["file"] for e in rounds], params.train.seed,
                                      teacher=params.train.teacher, bounds=bounds)
        run_training(arch, params, data, combined_hash(data_hash, mined_hash), model_dir,
                     experiment=MINE_EXPERIMENT, extra=extra, log=log)  # fmt: skip
        folder = out_dir / f"r{r}"
        if not (folder / "stats.json").is_file():
            policy, _ = load_controller(arch, model_dir, params.world)
            stats = _mine_one_round(policy, params, r, folder, log)
            write_json(folder / "stats.json", {**stats, "round": r})
        rounds.append({**json.loads((folder / "stats.json").read_text()), "file": f"r{r}/samples.parquet"})
    summary = {"mined": True, "rounds": rounds}
    write_json(out_dir / SUMMARY, summary)
    return summary


def _mine_one_round(policy: Policy, params: Params, round_: int, folder: Path, log) -> dict:
    """Roll ``policy`` out on round ``round_``'s fresh scenarios, label the expert from before
    every first contact, write ``folder/samples.parquet``; the round's counts."""
    import pyarrow.parquet as pq

    from multinav.data.labels import trajectories_to_table

    cfg = params.mine
    footprint = Footprint.from_params(params.world)
    by_combo: dict[str, list] = {}
    for sid, _, scenario in mining_scenarios(params, cfg.scenarios_per_combination, round_ - 1):
        by_combo.setdefault(scenario.key, []).append((sid, scenario))
    starts, contacts = [], {}
    for key, group in by_combo.items():
        found, offset = [], 0
        for part in run_policy(policy, [s for _, s in group], params):
            for e, step, scenario in mining_starts(part, footprint, cfg.steps_before_contact):
                found.append((f"{group[offset + e][0]}@{step}", scenario))
            offset += len(part.steps)
        contacts[key] = len(found) / len(group)
        starts += found
        log(f"mine r{round_} {key}: contact in {len(found)} of {len(group)} episodes")
    trajectories = label_starts(params, starts, cfg.expert_steps, worker_count(cfg.n_jobs))
    table = trajectories_to_table(trajectories)
    atomic_write(folder / "samples.parquet", lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    episodes = sum(len(g) for g in by_combo.values())
    return {"episodes": episodes, "contact_share": len(starts) / episodes, "contact_share_by_combination": contacts,
            "trajectories": len(trajectories), "samples": table.num_rows}  # fmt: skip
