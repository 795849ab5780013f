"""Stage `runtime`: per-step wall time of the MPC expert and of every model, in one run.

Writes reports/timing/runtime.json (multinav.evaluation.timing.runtime_table) and the table,
reports/timing/runtime.md: batch 1, CPU, the controller alone (graph building and forward pass, or
one MPC solve), warm-up calls excluded. Neither is a DVC output: wall times differ from run to run,
and every DVC output of the pipeline is the same bytes on every run of one machine.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tqdm import tqdm

from multinav.data.scenario_sets import read_scenarios
from multinav.evaluation.timing import runtime_table
from multinav.params import load_stage_params
from multinav.reporting.tables import runtime_page


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--scenarios", type=Path, default=Path("data/scenarios/test.parquet"))
    parser.add_argument("--models", type=Path, default=Path("data/models"), help="folder of {arch}/best.pt")
    parser.add_argument("--out", type=Path, default=Path("reports/timing"), help="folder of runtime.json and .md")
    args = parser.parse_args()

    params = load_stage_params(args.params, "runtime")
    rows = read_scenarios(args.scenarios)
    results = runtime_table(params, rows, args.models, lambda jobs: tqdm(jobs, desc="runtime", unit="job"))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "runtime.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "runtime.md").write_text(runtime_page(results))
    print(f"runtime -> {args.out}/runtime.json, runtime.md")


if __name__ == "__main__":
    main()
