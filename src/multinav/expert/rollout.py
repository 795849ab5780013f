"""Closed-loop expert trajectories (ORIGINAL_IMPLEMENTATION.md sections 3.4, 3.6-3.8).

For t = 1..T, from the current state s_{t-1}:

1. warm start: zeros at t = 1, then the previous plan shifted by one step with its last step held;
2. solve the MPC and keep the whole H-step plan as the label of s_{t-1};
3. s_t = f(s_{t-1}, u_0), plus the noise of :mod:`multinav.expert.noise` (the heading is then
   wrapped; J and the dynamics are periodic in it, so this changes nothing but the stored value);
4. stop early when the history holds more than ``stop_window`` states and, over the last
   ``stop_window`` of them, every vehicle has moved less than ``stop_tolerance`` in total and
   turned less than 2 ``stop_tolerance`` in total (wrapped differences).

Samples are s_0..s_{T'-1}, each with its plan; the final state is not a sample. A trajectory
succeeds when every vehicle ends within ``position_tolerance`` of its target position and
``angle_tolerance`` of its target heading.

:class:`ExpertPolicy` is the same expert as a closed-loop controller for one scene.
"""

from __future__ import annotations

import time

import numpy as np

from multinav.data.trajectories import ExpertTrajectory
from multinav.expert.noise import StateNoise
from multinav.expert.solvers import Problem, Solution, Solver, shift_and_hold, solver_from_params
from multinav.params import ExpertParams, LabelParams, WorldParams
from multinav.world.dynamics import angle_error, wrap_angle
from multinav.world.scenarios import Scenario
from multinav.world.stopping import StopRule, step_motion


def trajectory_rng(label_seed: int, scenario_seed: int) -> np.random.Generator:
    """The generator of one trajectory: a function of the stage seed and the scenario's seed
    only, so results do not depend on which worker runs which trajectory, or in what order."""
    return np.random.default_rng(np.random.SeedSequence([label_seed, int(scenario_seed)]))


def reached_goal(states: np.ndarray, targets: np.ndarray, label: LabelParams) -> bool:
    """Every vehicle within the position and heading tolerances of its target."""
    pos = np.hypot(states[:, 0] - targets[:, 0], states[:, 1] - targets[:, 1])
    head = angle_error(states[:, 2], targets[:, 2])
    return bool(np.all(pos < label.position_tolerance) and np.all(head < label.angle_tolerance))


def has_stopped(history: list[np.ndarray], label: LabelParams) -> bool:
    """The evaluation's stop rule (:class:`~multinav.world.stopping.StopRule`, ``label.stop_window``
    and ``label.stop_tolerance``) on the last states of ``history`` (each (N, 4)); like an episode,
    a run needs more than W states to stop."""
    if len(history) <= label.stop_window:
        return False
    moved, turned = step_motion(np.stack(history[-label.stop_window :]))
    return bool(StopRule.from_params(label).still(moved, turned).all())


def rollout_expert(
    scenario: Scenario,
    solver: Solver,
    horizon: int,
    label: LabelParams,
    rng: np.random.Generator,
    scenario_id: str = "",
) -> ExpertTrajectory:
    """Run the expert in closed loop from ``scenario.starts`` for ``label.steps`` steps."""
    if horizon < 1:
        raise ValueError(f"horizon must be at least 1, got {horizon}")
    model = solver.spec.model
    n = scenario.n_vehicles
    noise = StateNoise(label.noise, label.steps, rng)
    state = np.asarray(scenario.starts, dtype=float).copy()
    history = [state]
    plan = np.zeros((horizon, n, 2))
    previous: Solution | None = None
    states, controls, status, iters, costs, secs, msgs = [], [], [], [], [], [], []
    stopped = False
    for t in range(1, label.steps + 1):
        warm = plan if previous is None else shift_and_hold(previous.controls)
        problem = Problem(state, scenario.targets, scenario.obstacles)
        started = time.perf_counter()
        solution = solver.solve(problem, warm, previous)
        secs.append(time.perf_counter() - started)
        states.append(state)
        controls.append(solution.controls)
        status.append(solution.status)
        iters.append(solution.iterations)
        costs.append(solution.cost)
        if solution.status in ("failed", "error"):
            msgs.append(f"step {t - 1}: {solution.message}")
        nxt = noise(t, model.step(state, solution.controls[0]))
        nxt[:, 2] = wrap_angle(nxt[:, 2])
        state = nxt
        history.append(state)
        previous = solution
        if has_stopped(history, label):
            stopped = True
            break
    return ExpertTrajectory(
        scenario_id=scenario_id,
        targets=np.asarray(scenario.targets, dtype=float),
        obstacles=np.asarray(scenario.obstacles, dtype=float).reshape(-1, 3),
        states=np.stack(states),
        controls=np.stack(controls),
        status=status,
        iterations=np.asarray(iters, dtype=np.int64),
        cost=np.asarray(costs, dtype=float),
        seconds=np.asarray(secs, dtype=float),
        final_state=state,
        success=reached_goal(state, scenario.targets, label),
        stopped_early=stopped,
        messages=msgs,
    )


class ExpertPolicy:
    """The MPC expert as a closed-loop controller for one scene at a time.

    Usage::

        policy = ExpertPolicy.from_params(params.expert, params.world)
        solution = None
        for t in range(T):
            solution = policy.act(states, targets, obstacles, solution)
            states = model.step(states, solution.control)

    ``act`` takes the scene's current ``states`` (N, 4), ``targets`` (N, 3) and ``obstacles``
    (M, 3), and the :class:`Solution` it returned at the previous step (``None`` at the first
    step, or a bare plan (H, N, 2)). It warm-starts from that plan shifted by one step and returns
    the new :class:`Solution`; ``solution.control`` (N, 2) is the control to apply now and
    ``solution.controls`` (H, N, 2) the whole plan. It never raises on a failed solve: check
    ``solution.status``.
    """

    def __init__(self, solver: Solver, horizon: int):
        if horizon < 1:
            raise ValueError(f"horizon must be at least 1, got {horizon}")
        self.solver, self.horizon = solver, horizon

    @classmethod
    def from_params(cls, expert: ExpertParams, world: WorldParams,
                    solver: str | None = None) -> ExpertPolicy:
        return cls(solver_from_params(expert, world, solver), expert.horizon)

    def act(self, states: np.ndarray, targets: np.ndarray, obstacles: np.ndarray,
            previous: Solution | np.ndarray | None = None) -> Solution:
        states = np.asarray(states, dtype=float)
        obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        prior = previous.controls if isinstance(previous, Solution) else previous
        if prior is None or prior.shape != (self.horizon, states.shape[0], 2):
            warm, previous = np.zeros((self.horizon, states.shape[0], 2)), None
        else:
            warm = shift_and_hold(np.asarray(prior, dtype=float))
        duals_from = previous if isinstance(previous, Solution) else None
        return self.solver.solve(Problem(states, np.asarray(targets, float), obstacles), warm,
                                 duals_from)
