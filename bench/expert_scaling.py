"""The expert from 6 to 50 vehicles: the scene's problem against the local expert.

For each combination (default v6_o0, v10_o0, v20_o0, v50_o0, v50_o25) the script samples scenes
of the scale grid's growing arena (``scale.growing``: the 6-vehicle test density, the
collision-prone placement). Solvers (``--solvers``):

- ``local``, ``local2``: the local expert (``expert.scope: local``), Gauss-Seidel, 1 and 2 passes;
- ``jacobi``, ``jacobi2``: the same with ``local.update: jacobi``;
- ``group4``, ``group4x2``: 1 and 2 passes, each followed by the engaged groups of up to 4
  vehicles as one block (``local.group: 4``);
- ``ipopt``: the scene's whole problem by IPOPT (up to ``--scene-max`` vehicles);
- ``slsqp_fd``: the scene's whole problem by the original algorithm (up to ``--fd-max``).

**Replay.** One scene is driven by ``local`` for ``--record-steps`` steps (no noise) and
``--problems`` of its problems are replayed through every solver from the same warm start:
CPU ms per step on one core, the cost ratio J / J_min (J_min the lowest J any solver found on
that problem; mean and maximum), the 95th percentile of |delta steering| of the first control
against ``ipopt``'s plan where it ran, and the statuses.

**Closed loop** (``--rollouts K`` > 0). K more scenes, each driven by every solver for
``label.steps`` steps without noise: the share of vehicles within ``label.position_tolerance``
of their targets at the end, the share of runs in which two vehicle centres came closer than
the vehicle length, and the smallest centre gap seen.

The last line is a JSON object {combination: {"replay": {solver: {ms, cost_ratio_mean,
cost_ratio_max, steer_p95_vs_ipopt}}, "closed_loop": {solver: {reached, close_runs, min_gap}}}}.

    OMP_NUM_THREADS=1 .venv/bin/python bench/expert_scaling.py                  # about 15 minutes
    .venv/bin/python bench/expert_scaling.py --combos v6_o0 v10_o0 --rollouts 3 \
        --solvers local local2 jacobi ipopt                                      # about 40 minutes
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from multinav.expert.cost import CostSpec  # noqa: E402
from multinav.expert.local import LocalSolver  # noqa: E402
from multinav.expert.rollout import rollout_expert, trajectory_rng  # noqa: E402
from multinav.expert.solvers import Problem, control_box, make_solver, shift_and_hold  # noqa: E402
from multinav.params import load_params  # noqa: E402
from multinav.world.combinations import combination_counts  # noqa: E402
from multinav.world.dynamics import wrap_angle  # noqa: E402
from multinav.world.scenarios import sample_scenario  # noqa: E402

COMBOS = ("v6_o0", "v10_o0", "v20_o0", "v50_o0", "v50_o25")
LOCAL = {"local": (1, "gauss_seidel", 1), "local2": (2, "gauss_seidel", 1), "jacobi": (1, "jacobi", 1),
         "jacobi2": (2, "jacobi", 1), "group4": (1, "gauss_seidel", 4), "group4x2": (2, "gauss_seidel", 4)}
"""Local-expert rows: passes per step, update and largest group solved as one block."""
SCENE = {"ipopt": "scene_max", "slsqp_fd": "fd_max"}
"""Scene-problem rows and the argument that caps their vehicle count."""


def record_problems(local, scenario, horizon: int, steps: int, count: int):
    """``count`` (Problem, warm start) pairs spread over a noise-free run of the local expert."""
    model = local.spec.model
    state, warm = scenario.starts.astype(float), np.zeros((horizon, scenario.n_vehicles, 2))
    pool = []
    for _ in range(steps):
        problem = Problem(state, scenario.targets, scenario.obstacles)
        pool.append((problem, warm))
        solution = local.solve(problem, warm)
        state = model.step(state, solution.controls[0])
        state[:, 2] = wrap_angle(state[:, 2])
        warm = shift_and_hold(solution.controls)
    return [pool[i] for i in np.linspace(0, steps - 1, count).round().astype(int)]


def closed_loop(solver, scenario, label, horizon: int, length: float) -> dict:
    run = rollout_expert(scenario, solver, horizon, label, trajectory_rng(0, 0))
    positions = np.concatenate([run.states[..., :2], run.final_state[None, :, :2]])
    gaps = np.hypot(*(positions[:, :, None] - positions[:, None, :]).transpose(3, 0, 1, 2))
    gaps[:, np.arange(scenario.n_vehicles), np.arange(scenario.n_vehicles)] = np.inf
    reached = np.hypot(*(run.final_state[:, :2] - scenario.targets[:, :2]).T) < label.position_tolerance
    return {"reached": reached, "gap": float(gaps.min()), "close": bool(gaps.min() < length)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--combos", nargs="+", default=list(COMBOS))
    parser.add_argument("--solvers", nargs="+", default=["local", "local2", "ipopt", "slsqp_fd"],
                        choices=[*LOCAL, *SCENE])
    parser.add_argument("--problems", type=int, default=4, help="replayed problems per combination")
    parser.add_argument("--record-steps", type=int, default=30)
    parser.add_argument("--rollouts", type=int, default=0, help="closed-loop scenes per combination")
    parser.add_argument("--scene-max", type=int, default=20, help="most vehicles ipopt solves")
    parser.add_argument("--fd-max", type=int, default=6, help="most vehicles slsqp_fd solves")
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

    params = load_params(args.params)
    expert, arena = params.expert, params.scale.growing
    spec = CostSpec.from_params(expert, params.world)
    lower, upper = control_box(expert, params.world)
    vehicle = make_solver("slsqp", spec, lower, upper, expert.tol, expert.maxiter)
    label = params.label.model_copy(update={"noise": params.label.noise.model_copy(update={"enabled": False})})

    def solvers_for(n):
        chosen = {}
        for name in args.solvers:
            if name in LOCAL:
                sweeps, update, group = LOCAL[name]
                chosen[name] = LocalSolver(vehicle, expert.local.radius, sweeps, update, group)
            elif n <= getattr(args, SCENE[name]):
                chosen[name] = make_solver(name, spec, lower, upper, expert.tol, expert.maxiter,
                                           expert.ipopt)
        return chosen

    print(f"growing arena, horizon {expert.horizon}, {args.problems} problems and {args.rollouts} "
          f"closed-loop scenes per combination, local neighbourhood "
          f"{'by reach (exact)' if expert.local.radius is None else f'{expert.local.radius} m'}, one core")
    table = {}
    for key in args.combos:
        n, m = combination_counts(key)
        rng = np.random.default_rng(np.random.SeedSequence([args.seed, n, m]))
        layout = arena.layout(params.sample.layout, n)
        scenes = [sample_scenario(rng, n, m, layout, collision_mode=True) for _ in range(1 + args.rollouts)]
        recorder = LocalSolver(vehicle, expert.local.radius, 1)
        problems = record_problems(recorder, scenes[0], expert.horizon, args.record_steps, args.problems)
        solvers = solvers_for(n)
        for solver in solvers.values():
            solver.solve(*problems[0])  # builds and caches IPOPT's NLP outside the timing
        runs = {name: {"ms": [], "cost": [], "first": [], "status": {}} for name in solvers}
        for problem, warm in problems:  # the solvers take turns on each problem
            for name, solver in solvers.items():
                started = time.process_time()
                solution = solver.solve(problem, warm)
                runs[name]["ms"].append((time.process_time() - started) * 1e3)
                runs[name]["cost"].append(solution.cost)
                runs[name]["first"].append(solution.controls[0])
                runs[name]["status"][solution.status] = runs[name]["status"].get(solution.status, 0) + 1
        best = np.min([run["cost"] for run in runs.values()], axis=0)
        table[key] = {"replay": {}, "closed_loop": {}}
        print(f"{'combo':8} {'solver':8} {'ms/step':>9} {'J/J_min':>8} {'max':>7} {'steer p95':>9}  statuses")
        for name, run in runs.items():
            ratio = np.asarray(run["cost"]) / best
            steer = None
            if "ipopt" in runs:
                delta = np.abs(np.concatenate(run["first"]) - np.concatenate(runs["ipopt"]["first"]))
                steer = round(float(np.percentile(delta[:, 1], 95)), 4)
            row = {"ms": round(float(np.mean(run["ms"])), 1),
                   "cost_ratio_mean": round(float(ratio.mean()), 4),
                   "cost_ratio_max": round(float(ratio.max()), 4), "steer_p95_vs_ipopt": steer}
            table[key]["replay"][name] = row
            shown = "-" if steer is None else f"{steer:.4f}"
            print(f"{key:8} {name:8} {row['ms']:9.1f} {row['cost_ratio_mean']:8.4f} "
                  f"{row['cost_ratio_max']:7.4f} {shown:>9}  {run['status']}", flush=True)
        if args.rollouts:
            print(f"{'combo':8} {'solver':8} {'reached':>8} {'close':>6} {'min gap':>8}  ({args.rollouts} scenes, "
                  f"{label.steps} steps)")
        for name, solver in solvers.items() if args.rollouts else ():
            results = [closed_loop(solver, scene, label, expert.horizon, params.world.vehicle_length)
                       for scene in scenes[1:]]
            row = {"reached": round(float(np.concatenate([r["reached"] for r in results]).mean()), 3),
                   "close_runs": round(float(np.mean([r["close"] for r in results])), 3),
                   "min_gap": round(min(r["gap"] for r in results), 2)}
            table[key]["closed_loop"][name] = row
            print(f"{key:8} {name:8} {row['reached']:8.3f} {row['close_runs']:6.2f} {row['min_gap']:8.2f}",
                  flush=True)
    print(json.dumps(table))


if __name__ == "__main__":
    main()
