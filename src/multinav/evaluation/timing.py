"""Per-step wall time of controllers, measured side by side in one process.

What is timed is the controller alone: for a model, building the scene graph, the forward pass and
the conversion back to controls; for the MPC expert, one warm-started solve. The dynamics, the
stop rule and all bookkeeping run outside the timed region. Each controller drives its own closed
loop (batch 1, one scene at a time) so that it sees the states it would really see; the first
``warmup`` calls of every scene are not counted.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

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


def runtime_table(params, rows: Sequence, models_dir: Path, progress=lambda jobs: jobs, log=print) -> dict:
    """The ``runtime`` stage's table: per combination ``v{N}_o{M}`` the mean (and ``*_median``)
    milliseconds per control step of ``expert`` (up to ``runtime.expert_max_vehicles`` vehicles)
    and of each architecture whose ``models_dir/{arch}/best.pt`` exists (``original`` always),
    plus ``_meta`` with how it was measured. ``rows`` are test scenario rows; ``progress`` wraps
    the job list (a progress bar)."""
    import torch

    from multinav.evaluation.runner import select_scenarios
    from multinav.expert.rollout import ExpertPolicy
    from multinav.models.policy import Policy
    from multinav.models.registry import ARCHITECTURES
    from multinav.world.combinations import combination_counts

    cfg = params.runtime
    groups = select_scenarios(rows, per_combination=cfg.scenarios_per_combination)
    torch.set_num_threads(cfg.threads)
    bicycle = BicycleModel.from_params(params.world)
    controllers = {}
    for arch in ARCHITECTURES:
        source = "original" if arch == "original" else Path(models_dir) / arch / "best.pt"
        if arch == "original" or Path(source).exists():
            controllers[arch] = batch_policy_controller(Policy.load(source))
        else:
            log(f"runtime: no checkpoint for {arch} at {source}; skipped")
    expert = expert_controller(ExpertPolicy.from_params(params.expert, params.world))

    results: dict[str, dict] = {}
    jobs = [(key, name) for key in groups for name in ("expert", *controllers)
            if name != "expert" or combination_counts(key)[0] <= cfg.expert_max_vehicles]  # fmt: skip
    for key, name in progress(jobs):
        scenarios = [row[2] for row in groups[key]]
        timing = time_closed_loop(expert if name == "expert" else controllers[name], scenarios, bicycle,
                                  cfg.steps, cfg.warmup)  # fmt: skip
        results.setdefault(key, {})[name] = round(1000 * timing.mean_s, 4)
        results[key][f"{name}_median"] = round(1000 * timing.median_s, 4)
    results["_meta"] = {
        "unit": "milliseconds per control step (mean; *_median the median)",
        "batch": 1,
        "torch_threads": cfg.threads,
        "scenarios_per_combination": cfg.scenarios_per_combination,
        "steps_per_scenario": cfg.steps,
        "warmup_steps": cfg.warmup,
        "expert_solver": params.expert.solver,
        "expert_horizon": params.expert.horizon,
        "machine": f"{_cpu_name()}, {os.cpu_count()} cores",
    }
    return results


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()
