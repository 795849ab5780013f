"""Stage `study`: why the A-GNN as published falls short at this scale, from the committed variants.

Reads reports/variants/*/{params.yaml,training.json,summary/agnn.json}, the committed run's
reports/summary/ (its per-row reports/metrics/ for points evaluated on part of the rows) and its
training grid and schedule (params.yaml), the weights of the released checkpoint and the
shipped A-GNNs (their footprint, gap_weights.py) and the test scenarios (where the released
checkpoint's students err, gap_shift.py); writes the study's markdown
and figure (src/multinav/reporting/training_gap.py, its points gap_points.py, its findings
gap_findings.py).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from multinav.params import load_stage_params
from multinav.reporting.gap_points import CommittedRun, schedule_of
from multinav.reporting.training_gap import write_study


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--variants", type=Path, default=Path("reports/variants"))
    parser.add_argument("--summary", type=Path, default=Path("reports/summary"))
    parser.add_argument("--metrics", type=Path, default=Path("reports/metrics"),
                        help="the committed run's per-row metrics, for points evaluated on part of the rows")
    parser.add_argument("--released", type=Path, default=None,
                        help="the released checkpoint's weights file, for the footprint of its training")
    parser.add_argument("--models", type=Path, default=None,
                        help="the committed run's shipped models (reports/models), for its A-GNN's footprint")
    parser.add_argument("--scenarios", type=Path, default=None,
                        help="the committed test set, for where the released checkpoint's students err")
    parser.add_argument("--out", type=Path, default=Path("reports/study/README.md"))
    parser.add_argument("--figure", type=Path, default=Path("reports/figures/training_gap.png"))
    args = parser.parse_args()
    for folder in (args.variants, args.summary, args.metrics):
        if not folder.is_dir():
            parser.error(f"{folder}: no such folder")
    if args.released is not None and not args.released.is_file():
        parser.error(f"{args.released}: no such file")
    if args.scenarios is not None and not args.scenarios.is_file():
        parser.error(f"{args.scenarios}: no such file")
    if args.models is not None and not args.models.is_dir():
        parser.error(f"{args.models}: no such folder")
    params = load_stage_params(args.params, "study")
    committed = CommittedRun(scenes=sum(c.scenarios for c in params.sample.train),
                             keep_every=params.label.keep_every,
                             schedule=schedule_of(params.train.model_dump(mode="json")))  # fmt: skip
    print(write_study(args.variants, args.summary, args.out, args.figure, committed, args.metrics,
                      args.released, args.models and args.models / "agnn.pt", args.scenarios,
                      params.report.shift_scenarios), end="")


if __name__ == "__main__":
    main()
