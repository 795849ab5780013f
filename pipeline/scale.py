"""Stage `scale@{arch}`: closed loop on the scale grid -> reports/metrics/scale/{arch}.json.

The JSON holds ``{arena: {v{N}_o{M}: summary}}``, each summary with the Table I fields plus
``arena``, ``start_half_width`` and ``max_steps`` (multinav.evaluation.scale_grid); a controller not
in ``scale.controllers`` writes ``{}``. ``--filtered`` gets the same for the controller behind
the run-time safety filter when ``scale.safety_filter.enabled`` (else ``{}``). Logs one MLflow
run in the experiment ``evaluate``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from multinav.files import METRIC_DIGITS, write_json
from multinav.params import CONTROLLER_NAMES, load_stage_params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--arch", required=True, choices=CONTROLLER_NAMES)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--scenarios", type=Path, default=Path("data/scenarios/scale.parquet"))
    parser.add_argument("--model", type=Path, help="checkpoint file or folder (trained archs)")
    parser.add_argument("--metrics", type=Path, required=True)
    parser.add_argument("--filtered", type=Path, required=True, help="the same behind the safety filter")
    parser.add_argument("--no-mlflow", action="store_true")
    args = parser.parse_args()

    params = load_stage_params(args.params, "scale")
    scale = params.scale
    runs = {}
    for name, filtered, out in (("scale", False, args.metrics), ("scale_filtered", True, args.filtered)):
        if args.arch not in scale.controllers:
            why = f"not in scale.controllers ({', '.join(scale.controllers)})"
        elif filtered and not scale.safety_filter.enabled:
            why = "scale.safety_filter.enabled is false"
        else:
            runs[name] = (filtered, out)
            continue
        write_json(out, {})
        print(f"scale@{args.arch}: {why}; wrote {{}} to {out}")
    if not runs:
        return
    from tqdm import tqdm  # torch and the models only now: a controller that is off costs its start-up alone

    from multinav.data.scenario_sets import read_scenarios
    from multinav.evaluation.controllers import flat_metrics, log_evaluation, summary_lines
    from multinav.evaluation.scale_grid import evaluate_scale

    rows = read_scenarios(args.scenarios)
    metrics = {}
    for name, (filtered, out) in runs.items():
        start = time.perf_counter()
        try:
            with tqdm(total=scale.scenario_count(), desc=f"{name} {args.arch}", unit="ep") as bar:
                result = evaluate_scale(args.arch, args.model, scale, params.evaluate, params.world, rows,
                                        progress=bar.update, filtered=filtered)  # fmt: skip
        except ValueError as err:
            raise SystemExit(f"scale@{args.arch}: {err}") from None
        seconds = time.perf_counter() - start
        write_json(out, result, METRIC_DIGITS)
        print(f"scale@{args.arch}{' (safety filter)' if filtered else ''}: {scale.scenario_count()} episodes "
              f"in {seconds:.1f} s -> {out}")  # fmt: skip
        metrics[f"{name}/seconds"] = seconds
        for arena, rows_ in result.items():
            print(f" {arena}:\n" + "\n".join(summary_lines(rows_)))
            metrics |= flat_metrics(f"{name}/{arena}", rows_)
    if not args.no_mlflow:
        log_evaluation(f"scale-{args.arch}", args.arch, args.model, {"scale": scale.model_dump()}, metrics,
                       args.metrics)  # fmt: skip


if __name__ == "__main__":
    main()
