"""Stage `study`: why the A-GNN as published falls short at this scale, from the committed variants.

Reads reports/variants/*/{params.yaml,training.json,summary/agnn.json} and the committed run's
reports/summary/; writes the study's markdown and figure (src/multinav/reporting/study.py).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from multinav.reporting.study import write_study


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--variants", type=Path, default=Path("reports/variants"))
    parser.add_argument("--summary", type=Path, default=Path("reports/summary"))
    parser.add_argument("--out", type=Path, default=Path("reports/study/README.md"))
    parser.add_argument("--figure", type=Path, default=Path("reports/figures/training_gap.png"))
    args = parser.parse_args()
    for folder in (args.variants, args.summary):
        if not folder.is_dir():
            parser.error(f"{folder}: no such folder")
    print(write_study(args.variants, args.summary, args.out, args.figure), end="")


if __name__ == "__main__":
    main()
