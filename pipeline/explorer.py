"""Stage `explorer`: reports/explorer.html, the episode and attention explorer as one file.

The report's figure and attention scenarios (report.figure_*, report.attention_*), each driven by
the released checkpoint, the shipped models (reports/models/*.pt, which the report stage writes)
and pursuit, with the evaluator's step budget and stop rule; controls and every layer's attention
per step (src/multinav/explorer/export.py). Opens in any browser, no server.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from multinav.explorer.catalog import Catalog
from multinav.explorer.export import static_data, write_export
from multinav.params import load_stage_params
from multinav.reporting.paper import REPORT_ORDER


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--root", type=Path, default=Path("."), help="the run: data/scenarios/, reports/models/")
    parser.add_argument("--out", type=Path, default=Path("reports/explorer.html"))
    args = parser.parse_args()
    params = load_stage_params(args.params, "explorer")
    catalog = Catalog(args.root, params)
    groups = catalog.combinations("test")
    report = params.report
    wanted = [(report.figure_combination, report.figure_index), (report.attention_combination, report.attention_index)]
    absent = [f"{key}[{index}]" for key, index in wanted if index >= len(groups.get(key, []))]
    if absent:
        parser.error(f"the test set holds no scenario {', '.join(absent)} (report.figure_*, report.attention_*)")
    shipped = {c.id.removeprefix("shipped/") for c in catalog.controllers() if c.id.startswith("shipped/")}
    order = [f"shipped/{a}" if a in shipped else a for a in REPORT_ORDER
             if a in shipped or a in ("original", "pursuit")]  # fmt: skip
    controllers = order[:1] + ["original"] + [c for c in order[1:] if c != "original"]  # the first beside the released
    data = static_data(catalog, "test", [groups[key][index] for key, index in wanted], controllers)
    print(f"{write_export(args.out, data)}: {len(controllers)} controllers on {len(data['episodes'])} scenarios")


if __name__ == "__main__":
    main()
