"""Stage `evaluate@{arch}`: closed-loop rollouts on the test scenarios -> episodes and metrics.

Writes ``{out}/v{N}_o{M}.parquet`` (the episode tables of multinav.evaluation.episodes) and
``{metrics}`` (JSON keyed ``v{N}_o{M}`` with success_to_goal, collision_rate, step_efficiency,
episodes, all_success_share, trajectory_efficiency, ...), ``{summary}`` (the means over those rows,
multinav.evaluation.metrics.headline), and logs one MLflow run.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from tqdm import tqdm

from multinav.config import load_stage_params
from multinav.data.scenarios import read_scenarios
from multinav.evaluation.controllers import controller_names, load_controller
from multinav.evaluation.episodes import write_episodes
from multinav.evaluation.metrics import headline
from multinav.evaluation.runner import evaluate_policy, select_scenarios
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--arch", required=True, help="a registry architecture or 'pursuit'")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--scenarios", type=Path, default=Path("data/scenarios/test.parquet"))
    parser.add_argument("--model", type=Path, help="checkpoint file or folder (trained archs)")
    parser.add_argument("--out", type=Path, required=True, help="folder of episode tables")
    parser.add_argument("--metrics", type=Path, required=True, help="per-combination metrics JSON")
    parser.add_argument("--summary", type=Path, help="the one-line summary JSON (dvc metrics show)")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--no-mlflow", action="store_true")
    args = parser.parse_args()

    params = load_stage_params(args.params, "evaluate")
    cfg = params.evaluate
    if args.arch not in controller_names():
        parser.error(f"unknown architecture {args.arch!r}; choose one of {', '.join(controller_names())}")
    rows = read_scenarios(args.scenarios)
    groups = select_scenarios(rows, cfg.combinations, cfg.scenarios_per_combination)
    total = sum(len(g) for g in groups.values())
    torch.manual_seed(cfg.seed)
    policy, independent = load_controller(args.arch, args.model, params.world, args.device)
    if not cfg.step_efficiency:
        independent = None

    args.out.mkdir(parents=True, exist_ok=True)
    for stale in args.out.glob("*.parquet"):
        stale.unlink()
    summaries: dict[str, dict] = {}
    start = time.perf_counter()
    with tqdm(total=total, desc=f"evaluate {args.arch}", unit="ep") as bar:
        model, footprint = BicycleModel.from_params(params.world), Footprint.from_params(params.world)
        results = evaluate_policy(policy, rows, cfg, model, footprint, independent, bar.update)
        for res in results:
            write_episodes(res.episodes, args.out / f"{res.key}.parquet")
            summaries[res.key] = res.summary
    seconds = time.perf_counter() - start
    args.metrics.parent.mkdir(parents=True, exist_ok=True)
    args.metrics.write_text(json.dumps(summaries, indent=2) + "\n")
    if args.summary:
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        args.summary.write_text(json.dumps(headline(summaries), indent=2) + "\n")
    print(f"{args.arch}: {total} episodes in {seconds:.1f} s -> {args.out}, {args.metrics}")
    for key, s in summaries.items():
        rate = "-" if s["collision_rate"] is None else f"{s['collision_rate']:.2e}"
        eff = "-" if s["step_efficiency"] is None else f"{s['step_efficiency']:.3f}"
        print(f"  {key}: success {s['success_to_goal']:.4f}  collisions/m {rate}  step eff {eff}")
    if not args.no_mlflow:
        _log_run(args, params, summaries, seconds)


def _log_run(args, params, summaries: dict, seconds: float) -> None:
    import mlflow

    from multinav.evaluation.controllers import provenance
    from multinav.training.tracking import git_commit, log_params, open_experiment

    open_experiment(mlflow, "evaluate")
    with mlflow.start_run(run_name=f"evaluate-{args.arch}"):
        mlflow.set_tags({"stage": "evaluate", "arch": args.arch, "git_commit": git_commit(),
                         **provenance(args.arch, args.model)})  # fmt: skip
        log_params(mlflow, {"evaluate": params.evaluate.model_dump(), "arch": args.arch})
        metrics = {"eval/seconds": seconds}
        for key, s in summaries.items():
            for name, value in s.items():
                if isinstance(value, int | float):
                    metrics[f"eval/{key}/{name}"] = float(value)
        mlflow.log_metrics(metrics)
        mlflow.log_artifact(str(args.metrics))


if __name__ == "__main__":
    main()
