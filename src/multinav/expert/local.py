"""The local expert: each vehicle's own MPC problem against its neighbours' fixed plans.

A deviation for crowds (``expert.scope: local``). The scene's problem minimises J over every
vehicle's plan at once: 2 N H variables, and a dense SLSQP step costs O((N H)^3). Its vehicles
interact only through the pair terms, so holding the other plans fixed splits it into N
problems of 2 H variables each. Vehicle i's problem is

    min_{u_i}  J_i(u_i) = [i's distance, heading, obstacle and smoothness terms]
                          + pair_multiplier w_c sum_{k, j in N_i} [D_ijk < R_c] (1/D_ijk - 1/R_c),

with D_ijk the distance at step k between i's predicted position and j's position under j's
fixed plan, and N_i the vehicles within ``radius`` of i now. With N_i every other vehicle, J_i
differs from the scene's J (its other plans held) by a constant: it is exactly the scene
problem's block for u_i, and a fixed point of the passes is a point where no vehicle can lower J
alone (a Nash point of the shared cost; the scene's optimum is one, not the only one).

Each step makes ``sweeps`` passes over the vehicles, the first from the warm start (the
previous step's plans, shifted). ``update`` picks how a pass holds the others:

- ``gauss_seidel`` (block coordinate descent): vehicle by vehicle in index order, each against
  the latest plans of the others. Every vehicle minimises the same J over its own block and a
  solve is kept only where it lowers that block's cost (SLSQP stopped by ``maxiter`` can return a
  worse point than its start), so J never rises from pass to pass; but a point
  where no *single* vehicle can lower J stops it, such as four vehicles that meet in a crossing
  and wait at the pair margin, which the scene's solver resolves by moving them together.
- ``jacobi``: every vehicle against the plans of the previous pass, all at once (independent of
  the vehicles' order). No descent guarantee: both vehicles of a head-on pair swerve for a
  partner they expect to keep going, and J can rise; the simultaneous moves are also what can
  get a crossing out of a standstill.

Each problem is solved by ``slsqp`` (the same SLSQP, ``tol`` and ``maxiter``, with the analytic
gradient). The cost of a step grows with N times the neighbourhood, not with N^3.

The stored cost is the scene's J of the joined plan; the status is the worst vehicle's, in the
order of :data:`~multinav.expert.problem.STATUSES`; the iterations are the most any vehicle's
last solve took.
"""

from __future__ import annotations

import numpy as np

from multinav.expert.cost import CostSpec, predicted_states
from multinav.expert.problem import STATUSES, Problem, Solution, _Base
from multinav.expert.solvers import SlsqpSolver


class LocalSolver(_Base):
    """``sweeps`` passes of per-vehicle SLSQP problems, ``gauss_seidel`` or ``jacobi``."""

    name = "local"
    UPDATES = ("gauss_seidel", "jacobi")

    def __init__(self, spec: CostSpec, lower, upper, tol: float = 1e-5, maxiter: int = 100,
                 radius: float = 20.0, sweeps: int = 1, update: str = "gauss_seidel"):
        super().__init__(spec, lower, upper, tol, maxiter)
        if radius <= 0 or sweeps < 1 or update not in self.UPDATES:
            raise ValueError(f"local expert needs radius > 0, sweeps >= 1 and an update in "
                             f"{self.UPDATES}, got {radius}, {sweeps}, {update!r}")
        self.radius, self.sweeps, self.update = float(radius), int(sweeps), update
        self.vehicle = SlsqpSolver(spec, lower, upper, tol, maxiter, gradient="analytic")

    def neighbourhoods(self, state: np.ndarray) -> list[np.ndarray]:
        """For each vehicle, the indices of the other vehicles within ``radius`` of it now."""
        gap = np.hypot(*(state[:, None, :2] - state[None, :, :2]).transpose(2, 0, 1))
        near = (gap <= self.radius) & ~np.eye(state.shape[0], dtype=bool)
        return [np.flatnonzero(row) for row in near]

    def _solve(self, problem, warm, previous, started) -> Solution:
        model, state = self.spec.model, problem.state
        plan = self.clip(warm)
        groups = self.neighbourhoods(state)
        paths = predicted_states(model, state, plan)[..., :2]  # (H, N, 2): the others' positions
        answers: list[Solution] = [None] * len(groups)
        for _ in range(self.sweeps):
            held = paths.copy() if self.update == "jacobi" else paths  # gauss_seidel: the latest
            for i, others in enumerate(groups):
                own = slice(i, i + 1)
                block = Problem(state[own], problem.targets[own], problem.obstacles, held[:, others])
                answers[i] = self.vehicle.solve(block, plan[:, own])
                if answers[i].cost < self.vehicle.cost(block, plan[:, own]):
                    plan[:, own] = answers[i].controls
                    paths[:, own] = predicted_states(model, state[own], plan[:, own])[..., :2]
        status = max((answer.status for answer in answers), key=STATUSES.index)
        worst = [f"vehicle {i}: {a.message}" for i, a in enumerate(answers) if a.status == status]
        return self.finish(problem, warm, plan, status, max(a.iterations for a in answers),
                           started, worst[0] if status != "converged" else "")
