"""Stage `report`: reports/README.md (our tables beside the paper's) and reports/figures/."""

from __future__ import annotations

import argparse
from pathlib import Path

from multinav.params import load_stage_params
from multinav.reporting.document import build_report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--metrics", type=Path, default=Path("reports/metrics"))
    parser.add_argument("--eval", type=Path, default=Path("data/eval"))
    parser.add_argument("--models", type=Path, default=Path("data/models"))
    parser.add_argument("--labels", type=Path, default=Path("data/labels"))
    parser.add_argument("--out", type=Path, default=Path("reports"))
    args = parser.parse_args()
    params = load_stage_params(args.params, "report")
    readme = build_report(params, args.metrics, args.eval, args.models, args.labels, args.out)
    print(f"report -> {readme}")


if __name__ == "__main__":
    main()
