"""Evaluation throughput: one controller over the paper's 25 test combinations.

Runs the batched evaluation (rollouts, metrics, episode tables) on ``--measure`` scenarios of each
combination and, side by side in the same process, the same controller one scenario at a time
(batch 1, as the original evaluates) on the first ``--sequential`` scenarios of each. Prints the
time split (controller vs. simulator and metrics) and projects the batched rate to
``--per-combination`` scenarios (paper: 4000, i.e. 100,000 episodes). ``--measure 4000`` runs the
full paper-scale evaluation instead of projecting. The evaluation settings are those of
params.yaml's ``evaluate`` block (``chunk_scenes``: scenes per policy call; ``n_jobs``: worker
processes), overridable with ``--chunk-scenes`` (0: whole batch) and ``--n-jobs``; with workers the
controller's share of the time is not measured (null).

The last line is a JSON object: episodes, seconds, episodes_per_second, projected_episodes,
projected_seconds, sequential_episodes_per_second, speedup_vs_one_at_a_time, ...

    python bench/eval_throughput.py --arch original --measure 40
    python bench/eval_throughput.py --arch original --measure 4000 --n-jobs 2 --sequential 0
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from multinav.data.scenario_sets import draw_split
from multinav.evaluation.closed_loop import rollout
from multinav.evaluation.controllers import load_controller
from multinav.evaluation.runner import evaluate_policy
from multinav.params import load_params
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.stopping import StopRule

REPO = Path(__file__).resolve().parents[1]


class Timed:
    """A policy wrapper that adds up the time spent inside the controller."""

    def __init__(self, policy):
        self.policy, self.seconds, self.calls = policy, 0.0, 0

    def __call__(self, batch):
        start = time.perf_counter()
        out = self.policy(batch)
        self.seconds += time.perf_counter() - start
        self.calls += 1
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arch", default="original")
    parser.add_argument("--model", help="checkpoint (trained architectures)")
    parser.add_argument("--params", default=str(REPO / "params.yaml"))
    parser.add_argument("--measure", type=int, default=40, help="scenarios per combination run")
    parser.add_argument("--per-combination", type=int, default=4000, help="projection target")
    parser.add_argument("--sequential", type=int, default=1, help="one-at-a-time per combination")
    parser.add_argument("--batch-size", type=int, default=None)
    parser.add_argument("--chunk-scenes", type=int, default=None, help="scenes per policy call (0: whole batch)")
    parser.add_argument("--n-jobs", type=int, default=None, help="worker processes (joblib; -1: every CPU)")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--step-efficiency", action="store_true", help="include the edge-free run")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    params = load_params(args.params)
    combos = [c.model_copy(update={"scenarios": args.measure}) for c in params.sample.test]
    rows = list(draw_split("test", combos, params.sample.seed, params.sample.layout))
    cfg = params.evaluate.model_copy(
        update={
            "combinations": None,
            "scenarios_per_combination": args.measure,
            "step_efficiency": args.step_efficiency,
            **({"batch_size": args.batch_size} if args.batch_size else {}),
            **({"chunk_scenes": args.chunk_scenes or None} if args.chunk_scenes is not None else {}),
            **({"n_jobs": args.n_jobs} if args.n_jobs is not None else {}),
        }
    )
    policy, alone = load_controller(args.arch, args.model, params.world)
    world = params.world
    bicycle, footprint = BicycleModel.from_params(world), Footprint.from_params(world)
    joint, free = Timed(policy), Timed(alone)

    start = time.perf_counter()
    results = list(
        evaluate_policy(joint, rows, cfg, bicycle, footprint, free if args.step_efficiency else None)
    )
    seconds = time.perf_counter() - start
    episodes = sum(r.summary["episodes"] for r in results)
    steps = sum(r.summary["mean_steps"] * r.summary["episodes"] for r in results)
    # with worker processes the controller is timed there and its share is unknown here
    controller = joint.seconds + free.seconds if cfg.n_jobs == 1 else float("nan")

    first = [r for r in rows if int(r[0].rsplit("-", 1)[1]) < args.sequential]
    one = Timed(policy)
    start = time.perf_counter()
    for _, _, scenario in first:
        rollout(one, SceneBatch.from_scenarios([scenario]), bicycle, cfg.max_steps, StopRule.from_params(cfg))
    seq_seconds = time.perf_counter() - start

    rate = episodes / seconds
    seq_rate = len(first) / seq_seconds if first else None
    projected = len(combos) * args.per_combination
    print(f"controller {args.arch}, torch threads {args.threads}, batch {cfg.batch_size}, "
          f"chunk {cfg.chunk_scenes}, jobs {cfg.n_jobs}")  # fmt: skip
    print(f"batched:  {episodes} episodes ({steps / episodes:.1f} steps each) in {seconds:.1f} s "
          f"= {rate:.2f} episodes/s; controller {controller / seconds:.0%} of the time")  # fmt: skip
    if first:
        print(f"one at a time: {len(first)} episodes in {seq_seconds:.1f} s = {seq_rate:.3f} episodes/s, "
              f"{1e3 * one.seconds / one.calls:.1f} ms per controller step")  # fmt: skip
        print(f"speedup {rate / seq_rate:.1f}x")
    print(f"projected {projected} episodes: {projected / rate:.0f} s")
    summary = {
        "arch": args.arch,
        "threads": args.threads,
        "batch_size": cfg.batch_size,
        "chunk_scenes": cfg.chunk_scenes,
        "n_jobs": cfg.n_jobs,
        "step_efficiency_run": args.step_efficiency,
        "episodes": episodes,
        "seconds": round(seconds, 2),
        "episodes_per_second": round(rate, 3),
        "controller_share": None if cfg.n_jobs != 1 else round(controller / seconds, 3),
        "projected_episodes": projected,
        "projected_seconds": round(projected / rate, 1),
        "sequential_episodes": len(first),
        "sequential_episodes_per_second": round(seq_rate, 4) if first else None,
        "speedup_vs_one_at_a_time": round(rate / seq_rate, 2) if first else None,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
