"""Stage `evaluate@{arch}`: closed-loop rollouts on the test scenarios -> episodes and metrics.

Writes ``{out}/v{N}_o{M}.parquet`` (the episode tables of multinav.evaluation.episodes),
``{metrics}`` (JSON keyed ``v{N}_o{M}`` with success_to_goal, collision_rate, step_efficiency,
episodes, all_success_share, trajectory_efficiency, ...), ``{summary}`` (the means over those rows,
multinav.evaluation.metrics.headline), and logs one MLflow run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from tqdm import tqdm

from multinav.data.scenario_sets import read_scenarios
from multinav.evaluation.controllers import (
    controller_names,
    evaluate_controller,
    flat_metrics,
    log_evaluation,
    summary_lines,
)
from multinav.evaluation.episodes import write_episodes
from multinav.evaluation.metrics import headline
from multinav.evaluation.runner import select_scenarios
from multinav.files import METRIC_DIGITS, write_json
from multinav.params import load_stage_params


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
    total = sum(map(len, select_scenarios(rows, cfg.combinations, cfg.scenarios_per_combination).values()))
    args.out.mkdir(parents=True, exist_ok=True)
    for stale in args.out.glob("*.parquet"):
        stale.unlink()
    summaries: dict[str, dict] = {}
    start = time.perf_counter()
    with tqdm(total=total, desc=f"evaluate {args.arch}", unit="ep") as bar:
        for res in evaluate_controller(args.arch, args.model, cfg, params.world, rows,
                                       device=args.device, progress=bar.update):  # fmt: skip
            write_episodes(res.episodes, args.out / f"{res.key}.parquet")
            summaries[res.key] = res.summary
    seconds = time.perf_counter() - start
    write_json(args.metrics, summaries, METRIC_DIGITS)
    if args.summary:
        write_json(args.summary, headline(summaries), METRIC_DIGITS)
    print(f"{args.arch}: {total} episodes in {seconds:.1f} s -> {args.out}, {args.metrics}")
    print("\n".join(summary_lines(summaries)))
    if not args.no_mlflow:
        metrics = {"eval/seconds": seconds, **flat_metrics("eval", summaries)}
        log_evaluation(f"evaluate-{args.arch}", args.arch, args.model, {"evaluate": cfg.model_dump()}, metrics,
                       args.metrics)  # fmt: skip


if __name__ == "__main__":
    main()
