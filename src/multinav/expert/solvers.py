"""MPC solvers behind one interface: ``solver.solve(problem, warm) -> Solution``.

Every solver minimises the same cost J (:mod:`multinav.expert.cost`) over the control box and
reports J of the plan it returns, evaluated by :func:`~multinav.expert.cost.mpc_cost`, so costs
of different solvers compare like for like.

======== ================================================================================
name     method
======== ================================================================================
legacy   the original algorithm: scipy SLSQP, ``tol``, ``maxiter``, gradients by SciPy's
         forward finite differences of the plain-loop cost (2 N H + 1 evaluations each).
         Kept as the benchmark baseline.
slsqp_fd the original algorithm, faster (**the default**): the same SLSQP and SciPy's same
         forward differences (:func:`forward_differences`), with x and all 2 N H perturbed
         plans costed in one call of the compiled plain loop
         (:func:`~multinav.expert.compiled.loop_costs`, bit for bit :func:`mpc_cost_loop`).
         Its plans are identical to ``legacy``'s, iterate for iterate.
slsqp    the same SLSQP with the analytic (adjoint) gradient: faster again, but not the
         original's plans. The original's finite-difference gradients carry rounding noise
         that steers SLSQP's path: a warm start moved by 1e-12 changes the first steering of
         ``legacy`` by more than 0.1 rad for a few per cent of vehicles (``bench/label_speed.py``,
         row ``legacy~``), and any other gradient changes it as much.
ipopt    CasADi + IPOPT, multiple shooting, exact Hessian, kinks removed by an exact epigraph
         reformulation (:mod:`multinav.expert.ipopt`), warm-started.
best     ``slsqp`` and ``ipopt`` from the same warm start; keeps the lower J.
policy   no MPC: a trained controller's own control (``expert.policy``, the released
         checkpoint first) as a one-step plan (:mod:`multinav.expert.controller`).
======== ================================================================================

Status vocabulary (stored with every label): ``converged``, ``acceptable`` (IPOPT's acceptable
level), ``iteration_limit`` (hit ``maxiter``; the original used such plans as labels, and so do
we), ``failed`` (the solver gave up; the plan is finite but not trusted) and ``error`` (an
exception or a non-finite plan; the stored plan is then the clipped warm start). Only
:data:`~multinav.expert.statuses.GOOD_STATUSES` are labels a trainer should use.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import Bounds, minimize

from multinav.expert.compiled import loop_costs
from multinav.expert.cost import CostSpec, mpc_cost, mpc_cost_loop
from multinav.expert.problem import (  # noqa: F401 (re-exported: the solvers' interface)
    Problem,
    Solution,
    Solver,
    _Base,
    control_box,
    shift_and_hold,
)
from multinav.params import ExpertParams, IpoptParams, WorldParams

SOLVERS = ("slsqp_fd", "slsqp", "legacy", "ipopt", "best", "policy")
FD_STEP = float(np.sqrt(np.finfo(float).eps))
"""SciPy SLSQP's absolute finite-difference step (its ``eps`` option's default)."""


def forward_differences(costs, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                        step: float = FD_STEP) -> np.ndarray:
    """SciPy's forward-difference gradient of SLSQP (``jac=None``), bit for bit, with the cost
    of x0 and of all n perturbed points taken by one call ``costs(points (n + 1, n)) -> (n + 1,)``.

    The rule is SciPy's (``approx_derivative``, 2-point, absolute step): h_i = ``step``, or the
    relative step sign(x_i) max(1, |x_i|) ``step`` where x_i + h_i rounds back to x_i; a step
    that would leave the box is reversed if the reversed one fits, else shrunk to the far side;
    then dJ/dx_i = (J(x + h_i e_i) - J(x)) / ((x_i + h_i) - x_i).
    """
    sign = (x0 >= 0).astype(float) * 2 - 1
    h = np.full_like(x0, step)
    h = np.where((x0 + h) - x0 == 0, step * sign * np.maximum(1.0, np.abs(x0)), h)
    below, above = x0 - lower, upper - x0
    fits = np.abs(h) <= np.maximum(below, above)
    moved = x0 + h
    h = np.where(((moved < lower) | (moved > upper)) & fits, -h, h)
    h = np.where(~fits, np.where(above >= below, above, -below), h)
    points = np.repeat(x0[None], x0.size + 1, axis=0)
    index = np.arange(x0.size)
    points[index + 1, index] = x0 + h
    values = costs(points)
    return (values[1:] - values[0]) / ((x0 + h) - x0)


class SlsqpSolver(_Base):
    """scipy SLSQP on the flat plan ((k N) + i) 2 + c, as the original orders it.

    ``gradient`` picks how SLSQP gets dJ/du: ``analytic`` (the adjoint, :func:`mpc_cost`),
    ``loop`` (the original algorithm: SciPy's forward differences of :func:`mpc_cost_loop`, one
    call per perturbed plan) or ``batched`` (the same differences by :func:`forward_differences`,
    all perturbed plans costed in one :func:`~multinav.expert.compiled.loop_costs` call; every
    value equals the loop's, so SLSQP takes the same path).
    """

    NAMES = {"analytic": "slsqp", "loop": "legacy", "batched": "slsqp_fd"}

    def __init__(self, spec: CostSpec, lower, upper, tol: float = 1e-5, maxiter: int = 100,
                 gradient: str = "analytic"):
        super().__init__(spec, lower, upper, tol, maxiter)
        if gradient not in self.NAMES:
            raise ValueError(f"unknown SLSQP gradient {gradient!r}; choose one of {sorted(self.NAMES)}")
        self.gradient = gradient
        self.name = self.NAMES[gradient]
        self.takes_neighbours = gradient == "analytic"

    def _solve(self, problem, warm, previous, started) -> Solution:
        shape = warm.shape
        args = (self.spec, problem.state, problem.targets, problem.obstacles)
        lower = np.broadcast_to(self.lower, shape).ravel()
        upper = np.broadcast_to(self.upper, shape).ravel()
        if self.gradient == "analytic":
            def fun(flat):
                value, grad = mpc_cost(*args, flat.reshape(shape), grad=True,
                                       neighbours=problem.neighbours)
                return value, grad.ravel()
            jac = True
        elif self.gradient == "loop":
            def fun(flat):
                return mpc_cost_loop(*args, flat.reshape(shape))
            jac = None  # SciPy's own forward differences
        else:
            def costs(flats):
                return loop_costs(*args, flats.reshape((-1, *shape)))

            def fun(flat):
                return float(costs(flat)[0])

            def jac(flat):
                return forward_differences(costs, flat, lower, upper)
        res = minimize(fun, self.clip(warm).ravel(), jac=jac, method="SLSQP",
                       bounds=Bounds(lower, upper), tol=self.tol, options={"maxiter": self.maxiter})
        if res.status == 0:
            status = "converged"
        elif res.status == 9:
            status = "iteration_limit"
        else:
            status = "failed"
        return self.finish(problem, warm, res.x.reshape(shape), status, int(res.nit), started,
                           str(res.message))


class BestSolver(_Base):
    """Both ``slsqp`` and ``ipopt`` from the same warm start; the lower cost wins."""

    name = "best"

    def __init__(self, members: list[Solver]):
        first = members[0]
        super().__init__(first.spec, first.lower, first.upper, 0.0, 0)
        self.members = members

    def _solve(self, problem, warm, previous, started) -> Solution:
        answers = [m.solve(problem, warm, previous) for m in self.members]
        usable = [a for a in answers if a.status != "error"] or answers
        chosen = min(usable, key=lambda a: a.cost)
        chosen.message = f"{chosen.solver}: {chosen.message}"
        chosen.seconds = time.perf_counter() - started
        chosen.solver = self.name
        return chosen


def make_solver(name: str, spec: CostSpec, lower, upper, tol: float = 1e-5,
                maxiter: int = 100, ipopt: IpoptParams | None = None) -> Solver:
    """The solver called ``name`` (one of :data:`SOLVERS`) for cost ``spec`` and box bounds;
    ``tol`` and ``maxiter`` are SLSQP's, ``ipopt`` IPOPT's stopping rule."""
    if name not in SOLVERS:
        raise ValueError(f"unknown expert solver {name!r}; choose one of {', '.join(SOLVERS)}")
    if name == "policy":
        raise ValueError("solver 'policy' labels with a controller: build it by solver_from_params (expert.policy)")
    gradients = {solver: gradient for gradient, solver in SlsqpSolver.NAMES.items()}
    if name in gradients:
        return SlsqpSolver(spec, lower, upper, tol, maxiter, gradient=gradients[name])
    from multinav.expert.ipopt import IpoptSolver

    ipopt = ipopt or IpoptParams()
    interior = IpoptSolver(spec, lower, upper, ipopt.tol, ipopt.max_iter, ipopt.mu_init)
    if name == "ipopt":
        return interior
    return BestSolver([SlsqpSolver(spec, lower, upper, tol, maxiter), interior])


def solver_modules(expert: ExpertParams) -> tuple[str, ...]:
    """The modules beyond this one whose code :func:`solver_from_params` runs for ``expert``
    (:mod:`multinav.provenance`)."""
    if expert.scope == "local":
        return ("multinav.expert.local",)
    if expert.solver == "policy":
        from multinav.expert.controller import policy_modules

        return policy_modules(expert.policy)
    return ("multinav.expert.ipopt",) if expert.solver in ("ipopt", "best") else ()


def solver_from_params(expert: ExpertParams, world: WorldParams, name: str | None = None) -> Solver:
    """The configured solver (or ``name``), with the world's physics and the expert's cost;
    with ``expert.scope: local`` (and no ``name``) the local expert around ``slsqp``."""
    lower, upper = control_box(expert, world)
    if (name or expert.solver) == "policy":
        from multinav.expert.controller import PolicySolver

        return PolicySolver(CostSpec.from_params(expert, world), lower, upper, expert.policy)
    if expert.scope == "local" and name is None:
        from multinav.expert.local import LocalSolver

        vehicle = SlsqpSolver(CostSpec.from_params(expert, world), lower, upper, expert.tol, expert.maxiter)
        return LocalSolver(vehicle, expert.local.radius, expert.local.sweeps, expert.local.update,
                           expert.local.group)
    return make_solver(name or expert.solver, CostSpec.from_params(expert, world), lower, upper,
                       expert.tol, expert.maxiter, expert.ipopt)
