"""The local expert: each vehicle's own MPC problem against its neighbours' fixed plans.

A deviation for crowds (``expert.scope: local``). The scene's problem minimises J over every
vehicle's plan at once: 2 N H variables, and a dense SLSQP step costs O((N H)^3). Its vehicles
interact only through the pair terms, so holding the other plans fixed splits it into N
problems of 2 H variables each. Vehicle i's problem is

    min_{u_i}  J_i(u_i) = [i's distance, heading, obstacle and smoothness terms]
                          + pair_multiplier w_c sum_{k, j in N_i} [D_ijk < R_c] (1/D_ijk - 1/R_c),

with D_ijk the distance at step k between i's predicted position and j's position under j's
fixed plan, and N_i the vehicles i can meet within the horizon. By default (``radius`` null)
that is exact: from speed v_0 a vehicle moves at most R = H dt |v_0| + gamma a_max dt^2 H (H - 1) / 2
in H steps (speeds grow by at most gamma a_max dt a step, the decay only shrinks them), so a pair
further apart now than R_i + R_j + R_c has no active pair term under any plans, and N_i holds
every other pair. J_i then differs from the scene's J (the other plans held) by a constant: it is
exactly the scene problem's block for u_i, and a fixed point of the passes is a point where no
vehicle can lower J alone (a Nash point of the shared cost; the scene's optimum is one, not the
only one). A ``radius`` in metres instead keeps the vehicles within that distance now: fewer
terms, but pairs that close in from further away are left out, and J can rise.

Each step makes ``sweeps`` passes over the vehicles, the first from the warm start (the
previous step's plans, shifted). ``update`` picks how a pass holds the others:

- ``gauss_seidel`` (block coordinate descent): vehicle by vehicle in index order, each against
  the latest plans of the others. Every vehicle minimises the same J over its own block, and a
  solve is kept only where it lowers that block's cost (SLSQP stopped by ``maxiter`` can return
  a worse point than its start), so J never rises from pass to pass. But a point where no
  *single* vehicle can lower J stops it, such as vehicles that meet in a crossing and wait at
  the pair margin, which the scene's solver resolves by moving them together; a second pass
  frees some of them (``bench/expert_scaling.py --rollouts``).
- ``jacobi``: every vehicle against the plans of the previous pass, all at once (independent of
  the vehicles' order). No descent guarantee: both vehicles of a head-on pair swerve for a
  partner they expect to keep going, and J can rise; the simultaneous moves are also what can
  get a crossing out of a standstill.

With ``group`` above 1, each pass ends with the *engaged groups*: vehicles whose pair terms are
active under the current plans, connected pair by pair, up to ``group`` of them, each group
solved as one block against the others' plans (kept only where its cost falls, so J still never
rises). That moves several vehicles at once, as the scene's solver does.

Each problem is solved by ``slsqp`` (the same SLSQP, ``tol`` and ``maxiter``, with the analytic
gradient). The cost of a step grows with N times the neighbourhood, not with N^3.

The stored cost is the scene's J of the joined plan; the status is the worst vehicle's, in the
order of :data:`~multinav.expert.statuses.STATUSES`; the iterations are the most any vehicle's
last solve took.
"""

from __future__ import annotations

import numpy as np

from multinav.expert.cost import predicted_states
from multinav.expert.problem import Problem, Solution, Solver, _Base
from multinav.expert.statuses import STATUSES


class LocalSolver(_Base):
    """``sweeps`` passes of ``vehicle``'s per-vehicle problems, ``gauss_seidel`` or ``jacobi``.

    ``vehicle`` solves each vehicle's problem with its neighbours held (``slsqp``:
    ``make_solver("slsqp", ...)``); its cost, box and stopping rule are the local expert's.
    """

    name = "local"
    UPDATES = ("gauss_seidel", "jacobi")

    def __init__(self, vehicle: Solver, radius: float | None = None, sweeps: int = 2,
                 update: str = "gauss_seidel", group: int = 1):
        super().__init__(vehicle.spec, vehicle.lower, vehicle.upper, vehicle.tol, vehicle.maxiter)
        if not vehicle.takes_neighbours:
            raise ValueError(f"the local expert needs a solver that takes fixed neighbours (slsqp), not {vehicle.name}")
        if (radius is not None and radius <= 0) or sweeps < 1 or update not in self.UPDATES or group < 1:
            raise ValueError(f"local expert needs radius > 0 or None, sweeps >= 1, an update in "
                             f"{self.UPDATES} and group >= 1, got {radius}, {sweeps}, {update!r}, {group}")
        self.vehicle = vehicle
        self.radius = None if radius is None else float(radius)
        self.sweeps, self.update, self.group = int(sweeps), update, int(group)

    def reach(self, state: np.ndarray, horizon: int) -> np.ndarray:
        """(N,) the farthest each vehicle can move from where it is in ``horizon`` steps."""
        model = self.spec.model
        push = model.pedal_gain * float(np.abs(np.concatenate([self.lower[:1], self.upper[:1]])).max())
        return horizon * model.dt * np.abs(state[:, 3]) + push * model.dt**2 * horizon * (horizon - 1) / 2

    def neighbourhoods(self, state: np.ndarray, horizon: int) -> list[np.ndarray]:
        """For each vehicle, the indices of the others it can meet within ``horizon`` steps (or,
        with a ``radius``, that lie within it now)."""
        gap = np.hypot(*(state[:, None, :2] - state[None, :, :2]).transpose(2, 0, 1))
        if self.radius is None:
            reach = self.reach(state, horizon)
            near = gap < reach[:, None] + reach[None, :] + self.spec.weights.vehicle_margin
        else:
            near = gap <= self.radius
        near &= ~np.eye(state.shape[0], dtype=bool)
        return [np.flatnonzero(row) for row in near]

    def engaged_groups(self, paths: np.ndarray) -> list[np.ndarray]:
        """The groups of two to ``group`` vehicles whose pair terms are active under the plans
        ``paths`` (H, N, 2): two vehicles that come closer than the pair margin at some step are
        engaged, and a group is a connected set of engaged pairs. A larger group is left to the
        vehicles alone (its pairs one at a time lead a six-vehicle ring swap into a standstill
        that the vehicles alone resolve)."""
        n = paths.shape[1]
        gap = np.hypot(*(paths[:, :, None] - paths[:, None, :]).transpose(3, 0, 1, 2)).min(0)  # (N, N)
        engaged = (gap < self.spec.weights.vehicle_margin) & ~np.eye(n, dtype=bool)
        label = np.arange(n)
        for i, j in zip(*np.nonzero(np.triu(engaged))):  # union of the engaged pairs
            label[label == label[j]] = label[i]
        groups = (np.flatnonzero(label == root) for root in np.unique(label))
        return [members for members in groups if 1 < len(members) <= self.group]

    def _block(self, problem, plan, paths, held, members, neighbourhoods) -> tuple[Solution, bool]:
        """Solve the vehicles ``members`` together against the others' plans ``held`` (those in
        the members' ``neighbourhoods``); keep the answer in ``plan`` and ``paths`` where it
        lowers the block's cost."""
        model, state = self.spec.model, problem.state
        others = np.setdiff1d(np.concatenate([neighbourhoods[i] for i in members]), members)
        block = Problem(state[members], problem.targets[members], problem.obstacles, held[:, others])
        answer = self.vehicle.solve(block, plan[:, members])
        better = answer.cost < self.vehicle.cost(block, plan[:, members])
        if better:
            plan[:, members] = answer.controls
            paths[:, members] = predicted_states(model, state[members], plan[:, members])[..., :2]
        return answer, better

    def _solve(self, problem, warm, previous, started) -> Solution:
        model, state = self.spec.model, problem.state
        plan = self.clip(warm)
        near = self.neighbourhoods(state, plan.shape[0])
        paths = predicted_states(model, state, plan)[..., :2]  # (H, N, 2): the others' positions
        answers: list[Solution] = [None] * len(near)
        for _ in range(self.sweeps):
            held = paths.copy() if self.update == "jacobi" else paths  # gauss_seidel: the latest
            for i in range(len(near)):
                answers[i], _ = self._block(problem, plan, paths, held, np.array([i]), near)
            if self.group > 1:  # then the engaged groups, each as one block
                for members in self.engaged_groups(paths):
                    answer, kept = self._block(problem, plan, paths, paths, members, near)
                    for i in members if kept else ():
                        answers[i] = answer
        status = max((answer.status for answer in answers), key=STATUSES.index)
        message = "" if status == "converged" else next(
            f"vehicle {i}: {a.message}" for i, a in enumerate(answers) if a.status == status)
        return self.finish(problem, warm, plan, status, max(a.iterations for a in answers),
                           started, message)
