"""What every MPC solver shares: the problem, the answer and the base
class that keeps answers finite, inside the box and costed by the same J
(:mod:`multinav.expert.solvers` names the solvers and the statuses' meaning)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from multinav.expert.cost import CostSpec, check_problem, mpc_cost
from multinav.expert.statuses import GOOD_STATUSES
from multinav.params import ExpertParams, WorldParams


@dataclass(frozen=True)
class Problem:
    """One MPC problem: ``state`` (N, 4), ``targets`` (N, 3), ``obstacles`` (M, 3); optionally
    ``neighbours`` (H, K, 2), the positions over the horizon of vehicles whose plans are held
    fixed (:func:`~multinav.expert.cost.mpc_cost`; only the ``slsqp`` solver takes them)."""

    state: np.ndarray
    targets: np.ndarray
    obstacles: np.ndarray
    neighbours: np.ndarray | None = None

    @property
    def n_vehicles(self) -> int:
        return self.state.shape[0]

    @property
    def n_obstacles(self) -> int:
        return self.obstacles.shape[0]


@dataclass
class Solution:
    """A solver's answer: ``controls`` (H, N, 2), always finite and inside the box."""

    controls: np.ndarray
    cost: float
    status: str
    iterations: int
    solver: str
    seconds: float = 0.0
    message: str = ""
    duals: dict = field(default_factory=dict, repr=False)
    """Solver-specific warm-start data for the next, shifted problem (IPOPT multipliers)."""

    @property
    def control(self) -> np.ndarray:
        """The first control (N, 2): what a closed loop applies now."""
        return self.controls[0]

    @property
    def good(self) -> bool:
        return self.status in GOOD_STATUSES


class Solver(Protocol):
    name: str
    spec: CostSpec
    lower: np.ndarray
    upper: np.ndarray

    def solve(self, problem: Problem, warm: np.ndarray, previous: Solution | None = None) -> Solution:
        """Minimise J from the warm start ``warm`` (H, N, 2); ``previous`` may carry duals."""
        ...


def control_box(expert: ExpertParams, world: WorldParams) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper control bounds (2,) = [pedal, steering]; raises on an empty box."""
    if expert.control_lower is None:
        upper = np.array([world.pedal_max, world.steer_max], dtype=float)
        lower = -upper
    else:
        lower = np.asarray(expert.control_lower, dtype=float)
        upper = np.asarray(expert.control_upper, dtype=float)
    if not np.all(lower < upper):
        raise ValueError(f"expert control bounds inverted or empty: lower {lower}, upper {upper}")
    if max(abs(lower[1]), abs(upper[1])) >= math.pi / 2:
        raise ValueError("expert steering bounds must lie inside (-pi/2, pi/2): tan diverges")
    return lower, upper


def shift_and_hold(plan: np.ndarray) -> np.ndarray:
    """Drop the first step of a plan (H, N, 2) and repeat its last step (the next warm start)."""
    return np.concatenate([plan[1:], plan[-1:]], 0)


class _Base:
    name = "base"
    takes_neighbours = False
    """Whether the solver handles a :class:`Problem` with fixed ``neighbours``."""

    def __init__(self, spec: CostSpec, lower: np.ndarray, upper: np.ndarray, tol: float,
                 maxiter: int):
        self.spec, self.lower, self.upper = spec, np.asarray(lower), np.asarray(upper)
        self.tol, self.maxiter = tol, maxiter

    def clip(self, controls: np.ndarray) -> np.ndarray:
        return np.clip(controls, self.lower, self.upper)

    def cost(self, problem: Problem, controls: np.ndarray) -> float:
        return mpc_cost(self.spec, problem.state, problem.targets, problem.obstacles, controls,
                        neighbours=problem.neighbours)

    def fallback(self, problem: Problem, warm: np.ndarray, message: str, started: float,
                 iterations: int = 0) -> Solution:
        plan = self.clip(np.nan_to_num(warm, nan=0.0, posinf=0.0, neginf=0.0))
        cost = self.cost(problem, plan)
        return Solution(plan, cost, "error", iterations, self.name,
                        time.perf_counter() - started, message)

    def finish(self, problem: Problem, warm: np.ndarray, controls: np.ndarray, status: str,
               iterations: int, started: float, message: str = "", duals=None) -> Solution:
        if not np.all(np.isfinite(controls)):
            return self.fallback(problem, warm, f"non-finite plan ({message})", started, iterations)
        plan = self.clip(controls)
        cost = self.cost(problem, plan)
        if not math.isfinite(cost):
            return self.fallback(problem, warm, f"non-finite cost ({message})", started, iterations)
        return Solution(plan, cost, status, iterations, self.name,
                        time.perf_counter() - started, message, duals or {})

    def solve(self, problem: Problem, warm: np.ndarray, previous: Solution | None = None) -> Solution:
        started = time.perf_counter()
        check_problem(problem.state, problem.targets, problem.obstacles, warm)
        if problem.neighbours is not None:
            if not self.takes_neighbours:
                raise ValueError(f"solver {self.name} takes no fixed neighbours (slsqp does)")
            if problem.neighbours.ndim != 3 or problem.neighbours.shape[::2] != (warm.shape[0], 2):
                raise ValueError(f"neighbours must be ({warm.shape[0]}, K, 2), "
                                 f"got {problem.neighbours.shape}")
        try:
            return self._solve(problem, warm, previous, started)
        except Exception as exc:  # a failed solve is data, not a crash
            return self.fallback(problem, warm, f"{type(exc).__name__}: {exc}", started)

    def _solve(self, problem, warm, previous, started) -> Solution:
        raise NotImplementedError
