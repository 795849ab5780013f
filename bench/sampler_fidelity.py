"""Test-set obstacles against the original's batch rule: Kolmogorov-Smirnov, several seeds.

The original places the test obstacles of a whole row (4,000 problems) at once, widening the
search window by a counter the whole batch shares (ORIGINAL_IMPLEMENTATION.md section 4.5;
:func:`multinav.world.scenarios.original_batch_obstacles`). The pipeline draws each scenario on
its own; ``layout.obstacle_widening: batch`` (the default) reads the widening from a reference
batch's counter, ``scenario`` is the per-scenario rule it replaced. For each seed, the same
vehicle layouts get obstacles from the original rule and from both per-scenario rules; the
statistic is each obstacle centre's distance to the nearest straight start-target route.

    .venv/bin/python bench/sampler_fidelity.py                         # 6v2o, 4000 problems, 3 seeds
    .venv/bin/python bench/sampler_fidelity.py --batch 500 --seeds 2   # a quick look

The last line printed is a JSON object {"v{N}_o{M}": {"seed": {"median_original", "median_batch",
"median_scenario", "ks_p_batch", "ks_p_scenario"}}}.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy.stats import ks_2samp

from multinav.params import LayoutParams
from multinav.world.combinations import combination_counts
from multinav.world.scenarios import (
    batch_widening,
    original_batch_obstacles,
    sample_collision_vehicles,
    sample_obstacles,
)


def route_distances(starts: np.ndarray, targets: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Distance of every obstacle centre to the nearest straight start-target segment."""
    a, b = starts[:, None, :, :2], targets[:, None, :, :2]
    c = obstacles[:, :, None, :2]
    ab = b - a
    u = np.clip(((c - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    return np.linalg.norm(a + u[..., None] * ab - c, axis=-1).min(-1).ravel()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--combos", nargs="+", default=["v6_o2"])
    parser.add_argument("--batch", type=int, default=4000, help="problems per batch (the original's row)")
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    batch_rule = LayoutParams(widening_batch=args.batch)
    own_rule = LayoutParams(obstacle_widening="scenario")
    table = {}
    for key in args.combos:
        n, m = combination_counts(key)
        widening = batch_widening(n, m, batch_rule, True)
        table[key] = {}
        for seed in range(args.seeds):
            layouts = [sample_collision_vehicles(np.random.default_rng([seed, i]), n, batch_rule)
                       for i in range(args.batch)]
            starts, targets = np.stack([s for s, _ in layouts]), np.stack([t for _, t in layouts])
            original, counter = original_batch_obstacles(np.random.default_rng([seed, 1]), starts, targets,
                                                         m, batch_rule)  # fmt: skip
            ours = {name: np.stack([
                sample_obstacles(np.random.default_rng([seed, i, 2]), starts[i], targets[i], m, rule, "test",
                                 widen)  # fmt: skip
                for i in range(args.batch)]) for name, rule, widen in
                (("batch", batch_rule, widening), ("scenario", own_rule, None))}
            reference = route_distances(starts, targets, original)
            row = {"median_original": round(float(np.median(reference)), 3), "final_counter": int(counter[-1])}
            for name, obstacles in ours.items():
                distances = route_distances(starts, targets, obstacles)
                row[f"median_{name}"] = round(float(np.median(distances)), 3)
                row[f"ks_p_{name}"] = float(f"{ks_2samp(reference, distances).pvalue:.3g}")
            table[key][str(seed)] = row
            print(f"{key} seed {seed}: median distance to the routes: original {row['median_original']} m, "
                  f"batch widening {row['median_batch']} m (KS p {row['ks_p_batch']}), per-scenario "
                  f"widening {row['median_scenario']} m (KS p {row['ks_p_scenario']})", flush=True)
    print(json.dumps(table))


if __name__ == "__main__":
    main()
