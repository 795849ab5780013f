"""Labeler speed, cost and label fidelity on identical recorded MPC problems, one core.

For each combination (default 1v0o, 1v2o, 2v0o, 2v2o, 3v0o, 3v2o) the script records closed-loop
expert problems (state, shifted warm start) on training-like scenarios with the original's noise
model, then replays every recorded problem through every solver from the same warm start and
reports, per combination and solver:

- ms per step (mean CPU time of one solve: one core, robust to other processes) and the speed-up
  over ``legacy`` (the original algorithm: SLSQP with finite-difference gradients);
- the cost ratio J / J_legacy on each problem (mean and 95th percentile);
- the label's agreement with ``legacy``: the label is the plan's *first control*, so the 95th
  percentiles of |delta steering| (rad) and |delta pedal| over all vehicles, and the share of
  vehicles whose steering differs by more than 0.1 rad.

Rows ``local`` and ``local2`` (on request, ``--solvers ... local local2``) are the local expert
(``expert.scope: local``: each vehicle's own problem against the others' fixed plans) with one
and two passes per step: how far that deviation moves the label on the paper's scenes.

The row ``legacy~`` is ``legacy`` again from the warm start moved by Gaussian noise of 1e-12
(clipped to the box): how far the original algorithm's own label moves under a rounding-level
change, the floor of what any solver that is not bit for bit the original can reach. (It runs
as ``slsqp_fd``, whose plans are ``legacy``'s to the bit; the script checks that on every
problem it times both.)

All solvers minimise, and are scored on, the same cost: the original's, with its quirks switched
on (linear smoothness sum, ordered pairs), whatever params.yaml says. The problems are recorded
with ``slsqp_fd``, i.e. with the original algorithm's own plans, so no candidate solver sees warm
starts of its own making.

Last, per combination, the CPU time per iteration of scipy's SLSQP alone at the problem's size
(2 N H variables, a quadratic with a trivial cost): the floor of any solver that keeps SLSQP's
iterates, and so of ``slsqp_fd``.

The last line printed is a JSON object: {"v{N}_o{M}": {solver: {ms, speedup, cost_ratio_mean,
cost_ratio_p95, steer_p95, pedal_p95, steer_over_0p1}, ..., "default": {..., "solver": name},
"slsqp_ms_per_iteration": ms}}.

    OMP_NUM_THREADS=1 .venv/bin/python bench/label_speed.py            # about half an hour
    .venv/bin/python bench/label_speed.py --problems 4 --combos v1_o0  # a quick look
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import Bounds, minimize  # noqa: E402

from multinav.expert.cost import CostSpec  # noqa: E402
from multinav.expert.local import LocalSolver  # noqa: E402
from multinav.expert.noise import StateNoise  # noqa: E402
from multinav.expert.rollout import trajectory_rng  # noqa: E402
from multinav.expert.solvers import (  # noqa: E402
    Problem,
    control_box,
    make_solver,
    shift_and_hold,
)
from multinav.params import load_params  # noqa: E402
from multinav.world.combinations import combination_counts  # noqa: E402
from multinav.world.dynamics import wrap_angle  # noqa: E402
from multinav.world.scenarios import sample_scenario  # noqa: E402

COMBOS = ("v1_o0", "v1_o2", "v2_o0", "v2_o2", "v3_o0", "v3_o2")
PERTURBED = "legacy~"
PERTURBATION = 1e-12
LOCAL = {"local": 1, "local2": 2}
"""Local-expert rows and their passes per step."""


def candidate(name, spec, lower, upper, expert):
    """The solver of a table row (``legacy~`` runs as ``slsqp_fd`` from a moved warm start)."""
    if name in LOCAL:
        vehicle = make_solver("slsqp", spec, lower, upper, expert.tol, expert.maxiter)
        return LocalSolver(vehicle, expert.local.radius, LOCAL[name])
    return make_solver("slsqp_fd" if name == PERTURBED else name, spec, lower, upper,
                       expert.tol, expert.maxiter)


def slsqp_ms_per_iteration(n_vars: int, runs: int = 5) -> float:
    """CPU ms per iteration of scipy's SLSQP itself, on a box-bounded convex quadratic with
    ``n_vars`` variables whose cost and gradient take microseconds: the floor of any solver that
    keeps SLSQP's iterates."""
    rng = np.random.default_rng(n_vars)
    a = rng.normal(size=(n_vars, n_vars))
    q, b = a @ a.T / n_vars + np.eye(n_vars), 3.0 * rng.normal(size=n_vars)
    box = Bounds(-np.ones(n_vars), np.ones(n_vars))
    started, iterations = time.process_time(), 0
    for _ in range(runs):
        result = minimize(lambda x: (0.5 * x @ q @ x + b @ x, q @ x + b), np.zeros(n_vars), jac=True,
                          method="SLSQP", bounds=box, tol=1e-12, options={"maxiter": 100})
        iterations += result.nit
    return 1e3 * (time.process_time() - started) / iterations


def record_problems(spec, lower, upper, tol, maxiter, n, m, args, layout, label, collision_mode):
    """Closed-loop runs of the original algorithm; (Problem, warm start) pairs spread over them."""
    recorder = make_solver("slsqp_fd", spec, lower, upper, tol, maxiter)
    pool = []
    for s in range(args.scenarios):
        seed = int(np.random.SeedSequence([args.seed, n, m, s]).generate_state(1)[0])
        scenario = sample_scenario(np.random.default_rng(seed), n, m, layout,
                                   collision_mode=collision_mode)
        noise = StateNoise(label.noise, label.steps, trajectory_rng(args.seed, seed))
        state, warm = scenario.starts.astype(float), np.zeros((args.horizon, n, 2))
        for t in range(1, args.record_steps + 1):
            problem = Problem(state, scenario.targets, scenario.obstacles)
            pool.append((problem, warm))
            solution = recorder.solve(problem, warm)
            state = noise(t, spec.model.step(state, solution.controls[0]))
            state[:, 2] = wrap_angle(state[:, 2])
            warm = shift_and_hold(solution.controls)
    rng = np.random.default_rng([args.seed, n, m])
    pick = np.sort(rng.choice(len(pool), size=min(args.problems, len(pool)), replace=False))
    return [pool[i] for i in pick]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--combos", nargs="+", default=list(COMBOS))
    parser.add_argument("--solvers", nargs="+",
                        default=["legacy", PERTURBED, "slsqp_fd", "slsqp", "ipopt", "best"])
    parser.add_argument("--problems", type=int, default=48, help="problems per combination")
    parser.add_argument("--scenarios", type=int, default=3, help="recorded runs per combination")
    parser.add_argument("--record-steps", type=int, default=40, help="steps recorded per run")
    parser.add_argument("--horizon", type=int, default=None, help="default: expert.horizon")
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    params = load_params(args.params)
    expert, label = params.expert, params.label
    args.horizon = args.horizon or expert.horizon
    spec = CostSpec.from_params(expert, params.world).original()
    lower, upper = control_box(expert, params.world)
    default = expert.solver
    solvers = list(dict.fromkeys(["legacy", *args.solvers]))
    table = {}
    print(f"horizon {args.horizon}, {args.problems} problems per combination, default solver "
          f"{default!r}, cost: original (linear smoothness, ordered pairs), one core")
    header = f"{'combo':7} {'solver':8} {'ms/step':>8} {'speed-up':>8} {'J/J_leg':>8} " \
             f"{'p95':>7} {'steer p95':>9} {'pedal p95':>9} {'>0.1 rad':>8}  statuses"
    print(header)
    for key in args.combos:
        n, m = combination_counts(key)
        problems = record_problems(spec, lower, upper, expert.tol, expert.maxiter, n, m, args,
                                   params.sample.layout, label, params.sample.collision_mode)
        chosen = {name: candidate(name, spec, lower, upper, expert) for name in solvers}
        for solver in chosen.values():
            solver.solve(*problems[0])  # builds and caches the NLP outside the timing
        runs = {name: {"ms": [], "cost": [], "first": [], "status": {}} for name in solvers}
        # solvers take turns on each problem, so a load change on the shared machine hits all
        for index, (problem, warm) in enumerate(problems):
            plans = {}
            for name, solver in chosen.items():
                start = warm
                if name == PERTURBED:
                    noise = np.random.default_rng([args.seed, n, m, index]).normal(size=warm.shape)
                    start = np.clip(warm + PERTURBATION * noise, lower, upper)
                started = time.process_time()
                solution = solver.solve(problem, start)
                runs[name]["ms"].append((time.process_time() - started) * 1e3)
                runs[name]["cost"].append(solution.cost)
                runs[name]["first"].append(solution.controls[0])
                statuses = runs[name]["status"]
                statuses[solution.status] = statuses.get(solution.status, 0) + 1
                plans[name] = solution.controls
            if "slsqp_fd" in plans and not np.array_equal(plans["slsqp_fd"], plans["legacy"]):
                raise SystemExit(f"{key} problem {index}: slsqp_fd's plan differs from legacy's")
        reference = runs["legacy"]
        table[key] = {}
        for name, run in runs.items():
            ratio = np.asarray(run["cost"]) / np.asarray(reference["cost"])
            delta = np.abs(np.concatenate(run["first"]) - np.concatenate(reference["first"]))
            row = {"ms": round(float(np.mean(run["ms"])), 2),
                   "speedup": round(float(np.mean(reference["ms"]) / np.mean(run["ms"])), 1),
                   "cost_ratio_mean": round(float(ratio.mean()), 5),
                   "cost_ratio_p95": round(float(np.percentile(ratio, 95)), 5),
                   "steer_p95": round(float(np.percentile(delta[:, 1], 95)), 4),
                   "pedal_p95": round(float(np.percentile(delta[:, 0], 95)), 4),
                   "steer_over_0p1": round(float(np.mean(delta[:, 1] > 0.1)), 4)}
            table[key][name] = row
            print(f"{key:7} {name:8} {row['ms']:8.2f} {row['speedup']:8.1f} "
                  f"{row['cost_ratio_mean']:8.5f} {row['cost_ratio_p95']:7.4f} "
                  f"{row['steer_p95']:9.4f} {row['pedal_p95']:9.4f} {row['steer_over_0p1']:8.2%}"
                  f"  {run['status']}", flush=True)
        if default in table[key]:
            table[key]["default"] = {**table[key][default], "solver": default}
        floor = slsqp_ms_per_iteration(2 * n * args.horizon)
        table[key]["slsqp_ms_per_iteration"] = round(floor, 3)
        print(f"{key:7} scipy SLSQP alone: {floor:.2f} ms per iteration at {2 * n * args.horizon} variables")
    print(json.dumps(table))


if __name__ == "__main__":
    main()
