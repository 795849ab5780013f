"""Stage `runtime`: per-step wall time of the MPC expert and of every model, in one run.

Writes reports/metrics/runtime.json: per combination ``v{N}_o{M}`` the mean milliseconds per
control step of ``expert`` (up to runtime.expert_max_vehicles vehicles) and of each architecture
whose checkpoint exists, plus ``_meta`` with how it was measured. Batch 1, CPU, the controller
alone (graph building and forward pass, or one MPC solve), warm-up calls excluded.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import torch
from tqdm import tqdm

from multinav.config import load_stage_params
from multinav.data.scenarios import read_scenarios
from multinav.evaluation.runner import select_scenarios
from multinav.evaluation.runtime import batch_policy_controller, expert_controller, time_closed_loop
from multinav.expert.rollout import ExpertPolicy
from multinav.models.policy import Policy
from multinav.models.registry import ARCHITECTURES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--scenarios", type=Path, default=Path("data/scenarios/test.parquet"))
    parser.add_argument("--models", type=Path, default=Path("data/models"), help="folder of {arch}/best.pt")
    parser.add_argument("--out", type=Path, default=Path("reports/metrics/runtime.json"))
    args = parser.parse_args()

    params = load_stage_params(args.params, "runtime")
    cfg = params.runtime
    groups = select_scenarios(read_scenarios(args.scenarios), per_combination=cfg.scenarios_per_combination)
    torch.set_num_threads(cfg.threads)
    bicycle = params.world.bicycle()

    controllers = {}
    for arch in ARCHITECTURES:
        source = "original" if arch == "original" else args.models / arch / "best.pt"
        if arch == "original" or Path(source).exists():
            controllers[arch] = batch_policy_controller(Policy.load(source))
        else:
            print(f"runtime: no checkpoint for {arch} at {source}; skipped")
    expert = expert_controller(ExpertPolicy.from_params(params.expert, params.world))

    results: dict[str, dict] = {}
    jobs = [
        (key, name)
        for key in groups
        for name in ("expert", *controllers)
        if name != "expert" or _vehicles(key) <= cfg.expert_max_vehicles
    ]
    for key, name in tqdm(jobs, desc="runtime", unit="job"):
        scenarios = [row[2] for row in groups[key]]
        make = expert if name == "expert" else controllers[name]
        timing = time_closed_loop(make, scenarios, bicycle, cfg.steps, cfg.warmup)
        results.setdefault(key, {})[name] = round(1000 * timing.mean_s, 4)
        results[key][f"{name}_median"] = round(1000 * timing.median_s, 4)

    results["_meta"] = {
        "unit": "milliseconds per control step (mean; *_median the median)",
        "batch": 1,
        "torch_threads": cfg.threads,
        "scenarios_per_combination": cfg.scenarios_per_combination,
        "steps_per_scenario": cfg.steps,
        "warmup_steps": cfg.warmup,
        "expert_solver": params.expert.solver,
        "expert_horizon": params.expert.horizon,
        "machine": f"{_cpu_name()}, {os.cpu_count()} cores",
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"runtime -> {args.out}")


def _vehicles(key: str) -> int:
    return int(key.split("_")[0][1:])


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()


if __name__ == "__main__":
    main()
