"""Stage `headline`: every controller's mean success in one metrics file, reports/headline.json
(multinav.reporting.dvc_metrics), so `dvc exp show` names its columns agnn, gain, tconv, ...
"""

from __future__ import annotations

import argparse
from pathlib import Path

from multinav.reporting.dvc_metrics import write_headline


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--summary", type=Path, default=Path("reports/summary"))
    parser.add_argument("--out", type=Path, default=Path("reports/headline.json"))
    args = parser.parse_args()
    try:
        headline = write_headline(args.summary, args.out)
    except ValueError as err:
        raise SystemExit(f"headline: {err}") from None
    print(f"headline: {len(headline)} controllers -> {args.out}")


if __name__ == "__main__":
    main()
