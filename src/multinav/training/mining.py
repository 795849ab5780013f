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

This is a deviation from the paper, which trains on the expert's trajectories only; it is driven
by ``experiments/collision_mining.py`` and never by the default pipeline.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from multinav.config import Params
from multinav.data.scenarios import draw_split
from multinav.evaluation.closed_loop import Policy, Rollouts, StopRule, chunked, rollout
from multinav.evaluation.metrics import collision_flags
from multinav.expert.rollout import ExpertTrajectory
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import Scenario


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
    """Fresh scenarios of every training combination, ``per_combination`` each, for round ``round_``
    (round r draws indices r * per_combination onwards, so rounds never share a scenario)."""
    if per_combination < 1:
        raise ValueError(f"per_combination must be at least 1, got {per_combination}")
    cfg = params.sample
    combos = [c.model_copy(update={"scenarios": per_combination}) for c in cfg.train]
    return list(draw_split("mine", combos, cfg.seed, cfg.layout, cfg.collision_mode, first=round_ * per_combination))


def run_policy(policy: Policy, scenarios: Sequence[Scenario], params: Params) -> list[Rollouts]:
    """``policy`` in closed loop on ``scenarios`` as the evaluation runs it, one batch of
    ``evaluate.batch_size`` scenes (of one combination, so no padding) at a time."""
    cfg = params.evaluate
    model = BicycleModel.from_params(params.world)
    stop = StopRule.from_params(cfg)
    policy = chunked(policy, cfg.chunk_scenes)
    groups: dict[tuple[int, int], list[Scenario]] = {}
    for s in scenarios:
        groups.setdefault((s.n_vehicles, s.n_obstacles), []).append(s)
    out = []
    for group in groups.values():
        for lo in range(0, len(group), cfg.batch_size):
            batch = SceneBatch.from_scenarios(group[lo : lo + cfg.batch_size])
            out.append(rollout(policy, batch, model, cfg.max_steps, stop))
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
    on ``n_jobs`` worker processes (the label stage's engine)."""
    from tqdm import tqdm

    from multinav.expert.labeling import label_one, run_joblib

    mined = mined_label_params(params, steps)
    jobs = [(i, 0, mined, sid, 0, scenario) for i, (sid, scenario) in enumerate(starts)]
    results = tqdm(run_joblib(label_one, jobs, n_jobs), total=len(jobs), desc="expert", unit="traj",
                   disable=not progress)  # fmt: skip
    done = {tag[0]: traj for tag, traj in results}
    return [done[i] for i in range(len(jobs))]
