"""Stage `label`: closed-loop MPC expert rollouts over data/scenarios/train.parquet -> data/labels/.

Resumable: complete shards are kept (the output is declared `persist: true`), so a rerun after a
kill only labels what is missing. See src/multinav/data/labels.py for the shard schema.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from multinav.expert.labeling import LabelingError, run_labeling
from multinav.params import load_stage_params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--scenarios", type=Path, default=Path("data/scenarios/train.parquet"))
    parser.add_argument("--out", type=Path, default=Path("data/labels"))
    parser.add_argument("--timing", type=Path, default=None,
                        help="write the solver's ms per step here (not part of the labels)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()
    params = load_stage_params(args.params, "label")
    if not args.scenarios.exists():
        parser.error(f"{args.scenarios} does not exist; run `dvc repro sample` first")
    try:
        summary = run_labeling(params, args.scenarios, args.out, progress=not args.no_progress,
                               timing_path=args.timing)
    except LabelingError as err:
        parser.exit(1, f"{err}\n")
    print(json.dumps(summary["total"], indent=1))


if __name__ == "__main__":
    main()
