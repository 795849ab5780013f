"""Stage `curve@{arch}`: closed-loop success of every training snapshot (train.snapshot_every).

Evaluates data/models/{arch}/snapshots/epoch_*.pt on the test scenarios the evaluate block
selects and writes reports/metrics/curve/{arch}.json (src/multinav/evaluation/snapshots.py); kept
across runs, so a training that goes on adds only its new snapshots. One MLflow run per call.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from multinav.files import METRIC_DIGITS, write_json
from multinav.params import TRAINABLE_ARCHITECTURES, load_stage_params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--arch", required=True, choices=TRAINABLE_ARCHITECTURES)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--scenarios", type=Path, default=Path("data/scenarios/test.parquet"))
    parser.add_argument("--models", type=Path, required=True, help="the training folder (data/models/{arch})")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--no-mlflow", action="store_true")
    args = parser.parse_args()
    params = load_stage_params(args.params, "curve")
    if not args.scenarios.exists():
        parser.error(f"{args.scenarios} does not exist; run `dvc repro sample` first")
    if not any((args.models / "snapshots").glob("epoch_*.pt")):  # train.snapshot_every 0: before torch loads
        write_json(args.out, {}, METRIC_DIGITS)
        print(f"curve@{args.arch}: no snapshots in {args.models} (train.snapshot_every) -> {args.out}")
        return
    from multinav.data.scenario_sets import read_scenarios
    from multinav.evaluation.snapshots import evaluate_snapshots, log_curve

    points = evaluate_snapshots(args.arch, args.models, params.evaluate, params.world, read_scenarios(args.scenarios),
                                args.out)  # fmt: skip
    print(f"curve@{args.arch}: {len(points)} snapshots -> {args.out}")
    if points and not args.no_mlflow:
        log_curve(args.arch, args.models, points)


if __name__ == "__main__":
    main()
