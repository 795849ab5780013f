"""The ``ipopt`` solver: multiple shooting with an exact epigraph reformulation of J's kinks.

IPOPT applied to J directly stalls on its kinks (the norm at the target, the absolute heading
error, the margin hinges). Each is replaced by a slack variable with smooth constraints whose
optimum is the same (EXPERT_NOTES.md):

    distance   r_ik >= 0,   r_ik^2 >= ||p_ik - p*_i||^2                    (minimise w_d r)
    heading    s_ik >= e_ik,  s_ik >= -e_ik,   e = atan2(sin(psi - psi*), cos(psi - psi*))
    obstacle   c_iko >= 0,  c_iko >= h_o(||p_ik - c_o||^2) - 1/R_o          (minimise w_o c)
    vehicle    c_ijk >= 0,  c_ijk >= h_v(||p_ik - p_jk||^2) - 1/R_c         (unordered pairs,
                                                           weight doubled for ordered counting)

with h_o(q) = 1/(sqrt(q) - r_o + 1e-8) and h_v(q) = 1/sqrt(q). These are exact wherever the
distance to the obstacle's edge (or between centres) is at least ``NEAR`` = 0.1 m; closer in, h
continues as its second-order Taylor polynomial in q, which stays finite, smooth and convex, so
the solver never meets the pole at contact nor the clipped plateau inside an obstacle (where the
original cost is flat at 1e8 and has no gradient). Every returned plan is scored on the true J.

Multiple shooting: the states s_1..s_H are variables tied by the bicycle model as equality
constraints (heading unwrapped; the heading error wraps itself), which keeps the KKT system
sparse. Exact Hessian, MUMPS. The NLP is built once per (N, M, H) and cost definition and reused
with the problem data as parameters. Warm start: the controls from the given plan, the states by
rolling it out, each slack just above its tight value, and, when the previous solution is passed,
its bound and constraint multipliers shifted by one step like the plan.
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import casadi as ca
import numpy as np

from multinav.expert.cost import OBSTACLE_EPS, CostSpec, predicted_states
from multinav.expert.problem import Problem, Solution, _Base

NEAR = 0.1
"""Distance (m) below which the hinge functions continue as Taylor polynomials."""
SLACK_MARGIN = 1e-4
"""Initial slacks sit this far above their tight values."""

IPOPT_STATUS = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "acceptable",
    "Maximum_Iterations_Exceeded": "iteration_limit",
    "Maximum_CpuTime_Exceeded": "iteration_limit",
}


def _taylor_continued(q, q0, h, dh, d2h):
    """h(q) for q >= q0, its second-order Taylor polynomial about q0 below (all symbolic)."""
    dq = q - q0
    return ca.if_else(q >= q0, h(ca.fmax(q, q0)), h(q0) + dh(q0) * dq + 0.5 * d2h(q0) * dq**2)


def _obstacle_h(radius):
    # h(q) = 1/(sqrt(q) - r + eps);  dh/dq = -D^-2 / (2 s);  d2h/dq2 = D^-3 s^-2 / 2 + D^-2 s^-3 / 4
    def h(q):
        return 1.0 / (ca.sqrt(q) - radius + OBSTACLE_EPS)

    def dh(q):
        s = ca.sqrt(q)
        d = s - radius + OBSTACLE_EPS
        return -1.0 / (2.0 * d**2 * s)

    def d2h(q):
        s = ca.sqrt(q)
        d = s - radius + OBSTACLE_EPS
        return 1.0 / (2.0 * d**3 * s**2) + 1.0 / (4.0 * d**2 * s**3)

    return h, dh, d2h


def _pair_h():
    # h(q) = q^-1/2;  dh/dq = -q^-3/2 / 2;  d2h/dq2 = 3 q^-5/2 / 4
    return (lambda q: q**-0.5, lambda q: -0.5 * q**-1.5, lambda q: 0.75 * q**-2.5)


class _Layout:
    """Named blocks of the decision vector and of the constraint vector, horizon step first.

    Decision blocks: ``u`` (H, N, 2) controls; ``x`` (H, N, 4 or 3) states s_1..s_H (without the
    speed when it is eliminated); ``r`` (H, N) distance slacks; heading slacks ``sp``, ``sn``
    (H, N) with e = sp - sn (``split``) or ``s`` (H, N) with s >= |e| (``epigraph``);
    ``co`` (H, N, M) obstacle hinges; ``cv`` (H, P) vehicle-pair hinges (P unordered pairs).
    """

    def __init__(self, n: int, m: int, horizon: int, heading: str, velocity: str):
        self.n, self.m, self.h = n, m, horizon
        self.pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
        p = len(self.pairs)
        nx = 4 if velocity == "state" else 3
        head_vars = {"sp": (n,), "sn": (n,)} if heading == "split" else {"s": (n,)}
        self.var_shapes = {"u": (n, 2), "x": (n, nx), "r": (n,), **head_vars, "co": (n, m),
                           "cv": (p,)}
        self.con_shapes = {"dyn": (n, nx), "dist": (n,),
                           "head": (n,) if heading == "split" else (2, n),
                           "obs": (n, m), "veh": (p,)}
        self.slices, self.n_var = self._ranges(self.var_shapes)
        self.gslices, self.n_con = self._ranges(self.con_shapes)

    def _ranges(self, shapes: dict) -> tuple[dict, int]:
        out, start = {}, 0
        for key, shape in shapes.items():
            size = self.h * int(np.prod(shape))
            out[key] = slice(start, start + size)
            start += size
        return out, start

    def shape(self, key: str) -> tuple[int, ...]:
        return (self.h, *(self.var_shapes.get(key) or self.con_shapes[key]))


def _collision_terms(spec: CostSpec, lay: _Layout, co, cv, cur, obs, groups: dict, objective):
    """One step's obstacle and vehicle-pair rows: each slack (``co`` per vehicle and obstacle,
    ``cv`` per pair) bounds the continued penalty from above; returns ``objective`` with their
    weighted sums added, obstacles first."""
    w = spec.weights
    if co is not None:
        cols = []
        for o in range(obs.shape[0]):
            h, dh, d2h = _obstacle_h(obs[o, 2])
            q0 = (obs[o, 2] + NEAR) ** 2
            q = (cur[:, 0] - obs[o, 0]) ** 2 + (cur[:, 1] - obs[o, 1]) ** 2
            cols.append(co[:, o] - (_taylor_continued(q, q0, h, dh, d2h) - 1.0 / w.obstacle_margin))
        groups["obs"].append(ca.reshape(ca.horzcat(*cols).T, -1, 1))
        objective += w.obstacle * ca.sum1(ca.sum2(co))
    if cv is not None:
        h, dh, d2h = _pair_h()
        for p, (i, j) in enumerate(lay.pairs):
            q = (cur[i, 0] - cur[j, 0]) ** 2 + (cur[i, 1] - cur[j, 1]) ** 2
            groups["veh"].append(cv[p] - (_taylor_continued(q, NEAR**2, h, dh, d2h) - 1.0 / w.vehicle_margin))
        objective += w.vehicle * spec.pair_multiplier * ca.sum1(cv)
    return objective


def _build(spec: CostSpec, n: int, m: int, horizon: int, heading: str, velocity: str,
           options: tuple):
    """CasADi NLP (solver, layout, constraint bounds) for N vehicles, M obstacles, horizon H."""
    lay = _Layout(n, m, horizon, heading, velocity)
    model, w = spec.model, spec.weights
    wv = ca.SX.sym("w", lay.n_var)
    par = ca.SX.sym("p", n * 4 + n * 3 + m * 3)
    s0 = ca.reshape(par[: n * 4], 4, n).T  # rows are vehicles
    tgt = ca.reshape(par[n * 4: n * 7], 3, n).T
    obs = ca.reshape(par[n * 7:], 3, m).T if m else None

    def block(key, k):
        """Block ``key`` at horizon step k: an SX matrix with one row per vehicle (or pair)."""
        shape = lay.var_shapes[key]
        size = int(np.prod(shape))
        start = lay.slices[key].start + k * size
        seg = wv[start: start + size]
        width = shape[1] if len(shape) == 2 else 1
        return ca.reshape(seg, width, shape[0]).T if size else seg

    groups = {key: [] for key in lay.con_shapes}
    objective = 0
    speed = s0[:, 3]
    for k in range(horizon):
        u = block("u", k)
        prev = s0[:, :3] if k == 0 else block("x", k - 1)[:, :3]
        if velocity == "state" and k > 0:
            speed = block("x", k - 1)[:, 3]
        x, y, psi = prev[:, 0], prev[:, 1], prev[:, 2]
        cur = block("x", k)
        nxt = [x + speed * ca.cos(psi) * model.dt,
               y + speed * ca.sin(psi) * model.dt,
               psi + speed * model.dt * ca.tan(u[:, 1]) / model.wheelbase]
        new_speed = model.velocity_decay * speed + model.pedal_gain * u[:, 0] * model.dt
        if velocity == "state":
            nxt.append(new_speed)
        else:
            speed = new_speed
        groups["dyn"].append(ca.reshape((cur - ca.horzcat(*nxt)).T, -1, 1))

        r = block("r", k)
        dx, dy = cur[:, 0] - tgt[:, 0], cur[:, 1] - tgt[:, 1]
        groups["dist"].append(r**2 - (dx**2 + dy**2))
        objective += w.distance * ca.sum1(r)
        err = ca.atan2(ca.sin(cur[:, 2] - tgt[:, 2]), ca.cos(cur[:, 2] - tgt[:, 2]))
        if heading == "split":
            sp, sn = block("sp", k), block("sn", k)
            groups["head"].append(sp - sn - err)
            objective += w.heading * ca.sum1(sp + sn)
        else:
            s = block("s", k)
            groups["head"].append(ca.vertcat(s - err, s + err))
            objective += w.heading * ca.sum1(s)
        objective = _collision_terms(spec, lay, block("co", k) if m else None, block("cv", k) if lay.pairs else None,
                                     cur, obs, groups, objective)  # fmt: skip
    if w.smoothness > 0 and horizon > 1:
        us = [block("u", k) for k in range(horizon)]
        if spec.smoothness_form == "linear":
            objective += w.smoothness * ca.sum1(ca.sum2(us[-1] - us[0]))
        else:
            objective += w.smoothness * sum(ca.sum1(ca.sum2((us[k + 1] - us[k]) ** 2))
                                            for k in range(horizon - 1))
    g = ca.vertcat(*(ca.vertcat(*parts) for parts in groups.values() if parts))
    assert g.shape[0] == lay.n_con, (g.shape, lay.n_con)
    solver = ca.nlpsol("expert", "ipopt", {"x": wv, "p": par, "f": objective, "g": g},
                       dict(options))
    lbg = np.zeros(lay.n_con)
    ubg = np.full(lay.n_con, np.inf)
    ubg[lay.gslices["dyn"]] = 0.0
    if heading == "split":
        ubg[lay.gslices["head"]] = 0.0
    return solver, lay, lbg, ubg


_BUILD_LOCK = threading.Lock()


@lru_cache(maxsize=32)
def _cached_build(spec: CostSpec, n: int, m: int, horizon: int, heading: str, velocity: str,
                  options: tuple):
    with _BUILD_LOCK:
        return _build(spec, n, m, horizon, heading, velocity, options)


def _shift(arr: np.ndarray) -> np.ndarray:
    """Shift-and-hold along the horizon axis (axis 0)."""
    return np.concatenate([arr[1:], arr[-1:]], 0)


class IpoptSolver(_Base):
    """CasADi + IPOPT on the reformulated problem; see the module docstring."""

    name = "ipopt"

    def __init__(self, spec: CostSpec, lower, upper, tol: float = 1e-6, max_iter: int = 500,
                 mu_init: float = 0.1, heading: str = "split", velocity: str = "state",
                 warm_duals: bool = False, extra: dict | None = None):
        super().__init__(spec, lower, upper, tol, max_iter)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.tol": tol, "ipopt.max_iter": max_iter,
                "ipopt.hessian_approximation": "exact", "ipopt.linear_solver": "mumps",
                "ipopt.mu_init": mu_init}
        if warm_duals:
            opts.update({"ipopt.warm_start_init_point": "yes",
                         "ipopt.warm_start_bound_push": 1e-6,
                         "ipopt.warm_start_mult_bound_push": 1e-6})
        opts.update(extra or {})
        self.options = tuple(sorted(opts.items()))
        self.heading, self.velocity, self.warm_duals = heading, velocity, warm_duals

    def initial_guess(self, lay: _Layout, problem: Problem, plan: np.ndarray) -> np.ndarray:
        """Decision vector from a plan: states by rollout, slacks just above their tight values."""
        w = self.spec.weights
        # the NLP's heading is unwrapped (continuous from psi_0)
        states = predicted_states(self.spec.model, problem.state, plan, wrap=False)
        px, py, psi = states[..., 0], states[..., 1], states[..., 2]
        blocks = {"u": plan, "x": states[..., : lay.var_shapes["x"][1]],
                  "r": np.hypot(px - problem.targets[:, 0], py - problem.targets[:, 1])}
        err = (psi - problem.targets[:, 2] + math.pi) % (2 * math.pi) - math.pi
        if "s" in lay.var_shapes:
            blocks["s"] = np.abs(err)
        else:
            blocks["sp"], blocks["sn"] = np.maximum(err, 0), np.maximum(-err, 0)
        ob = problem.obstacles
        d = np.hypot(px[..., None] - ob[:, 0], py[..., None] - ob[:, 1]) - ob[:, 2]
        d = np.maximum(d, NEAR) + OBSTACLE_EPS
        blocks["co"] = np.maximum(1 / d - 1 / w.obstacle_margin, 0)
        if lay.pairs:
            i, j = np.array(lay.pairs).T
            dd = np.maximum(np.hypot(px[:, i] - px[:, j], py[:, i] - py[:, j]), NEAR)
            blocks["cv"] = np.maximum(1 / dd - 1 / w.vehicle_margin, 0)
        x0 = np.zeros(lay.n_var)
        for key, value in blocks.items():
            slack = 0.0 if key in ("u", "x") else SLACK_MARGIN
            x0[lay.slices[key]] = (np.asarray(value) + slack).ravel()
        return x0

    def _solve(self, problem, warm, previous, started) -> Solution:
        n, m, horizon = problem.n_vehicles, problem.n_obstacles, warm.shape[0]
        solver, lay, lbg, ubg = _cached_build(self.spec, n, m, horizon, self.heading,
                                              self.velocity, self.options)
        plan = self.clip(warm)
        lbx = np.full(lay.n_var, -np.inf)
        ubx = np.full(lay.n_var, np.inf)
        lbx[lay.slices["u"]] = np.broadcast_to(self.lower, plan.shape).ravel()
        ubx[lay.slices["u"]] = np.broadcast_to(self.upper, plan.shape).ravel()
        for key in lay.var_shapes:
            if key not in ("u", "x", "s"):
                lbx[lay.slices[key]] = 0.0
        par = np.concatenate([problem.state.ravel(), problem.targets.ravel(),
                              problem.obstacles.ravel()])
        args = {"x0": self.initial_guess(lay, problem, plan), "p": par, "lbx": lbx, "ubx": ubx,
                "lbg": lbg, "ubg": ubg}
        if self.warm_duals and previous is not None and "lam_x" in previous.duals:
            args["lam_x0"] = _shift_blocks(lay, previous.duals["lam_x"], lay.slices)
            args["lam_g0"] = _shift_blocks(lay, previous.duals["lam_g"], lay.gslices)
        out = solver(**args)
        stats = solver.stats()
        status = IPOPT_STATUS.get(stats["return_status"], "failed")
        wopt = np.asarray(out["x"]).ravel()
        duals = {"lam_x": np.asarray(out["lam_x"]).ravel(),
                 "lam_g": np.asarray(out["lam_g"]).ravel()}
        iterations = int(stats.get("iter_count", 0))
        if not 0 <= iterations <= self.maxiter:  # IPOPT failing before its first iteration
            iterations = 0                         # reports an uninitialised count
        return self.finish(problem, warm, wopt[lay.slices["u"]].reshape(plan.shape), status,
                           iterations, started, stats["return_status"], duals)


def _shift_blocks(lay: _Layout, vec: np.ndarray, slices: dict) -> np.ndarray:
    """Shift-and-hold every block of a multiplier vector along its horizon axis."""
    out = np.empty_like(vec)
    for key, sl in slices.items():
        out[sl] = _shift(vec[sl].reshape(lay.shape(key))).ravel()
    return out
