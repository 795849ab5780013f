"""Per-step wall time of controllers, measured side by side in one process.

What is timed is the controller alone: for a model, building the scene graph, the forward pass and
the conversion back to controls; for the MPC expert, one warm-started solve. The dynamics, the
stop rule and all bookkeeping run outside the timed region. Each controller drives its own closed
loop (batch 1, one scene at a time) so that it sees the states it would really see; the first
``warmup`` calls of every scene are not counted.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.scenarios import Scenario

# One closed-loop controller for a single scene: (states (N, 4), memory) -> (controls (N, 2), memory).
SceneController = Callable[[np.ndarray, object], tuple[np.ndarray, object]]


@dataclass(frozen=True)
class Timing:
    """Seconds per counted call: mean, median and the number of calls."""

    mean_s: float
    median_s: float
    calls: int

    def as_ms(self) -> dict[str, float | int]:
        return {"mean_ms": 1000 * self.mean_s, "median_ms": 1000 * self.median_s, "calls": self.calls}


def time_closed_loop(
    make_controller: Callable[[Scenario], SceneController],
    scenarios: Sequence[Scenario],
    model: BicycleModel,
    steps: int,
    warmup: int,
) -> Timing:
    """Run each scenario for ``steps`` controller calls and time the calls after ``warmup``."""
    if steps <= warmup:
        raise ValueError(f"steps ({steps}) must exceed warmup ({warmup})")
    samples: list[float] = []
    for scenario in scenarios:
        control = make_controller(scenario)
        states, memory = scenario.starts.copy(), None
        for k in range(steps):
            tic = time.perf_counter()
            u, memory = control(states, memory)
            elapsed = time.perf_counter() - tic
            if k >= warmup:
                samples.append(elapsed)
            states = model.step(states, model.clip_control(np.asarray(u, float)))
    return Timing(float(np.mean(samples)), float(np.median(samples)), len(samples))


def batch_policy_controller(
    policy: Callable[[SceneBatch], np.ndarray],
) -> Callable[[Scenario], SceneController]:
    """Adapt a batch policy (:mod:`multinav.evaluation.closed_loop` protocol) to one scene."""

    def make(scenario: Scenario) -> SceneController:
        batch = SceneBatch.from_scenarios([scenario])

        def control(states: np.ndarray, memory: object) -> tuple[np.ndarray, object]:
            return policy(batch.with_states(states[None]))[0], None

        return control

    return make


def expert_controller(expert) -> Callable[[Scenario], SceneController]:
    """Adapt :class:`multinav.expert.rollout.ExpertPolicy` (warm-started from its last plan)."""

    def make(scenario: Scenario) -> SceneController:
        def control(states: np.ndarray, previous: object) -> tuple[np.ndarray, object]:
            solution = expert.act(states, scenario.targets, scenario.obstacles, previous)
            return solution.control, solution

        return control

    return make
