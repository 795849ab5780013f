"""Stage `sample_scale`: the scale grid's layouts (8 to 50 vehicles) -> data/scenarios/scale.parquet.

Two arenas (``scale.fixed``, ``scale.growing``), each its own seed stream (splits ``scale-fixed``
and ``scale-growing``), disjoint from the training and test scenarios; see multinav.evaluation.scale_grid.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tqdm import tqdm

from multinav.data.scenario_sets import draw_scale, scenarios_to_table, write_scenarios
from multinav.params import load_stage_params
from multinav.world.combinations import combination_counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--out", type=Path, default=Path("data/scenarios/scale.parquet"))
    args = parser.parse_args()
    params = load_stage_params(args.params, "sample_scale")
    scale = params.scale
    rows = draw_scale(scale, params.sample.seed, params.sample.layout)
    table = scenarios_to_table(None, tqdm(rows, total=scale.scenario_count(), desc="sample scale", unit="scn"))
    write_scenarios(table, args.out)
    for name, arena in scale.arenas().items():
        for key in arena.combinations:
            n = combination_counts(key)[0]
            print(f"scale-{name} {key}: start square {2 * arena.half_width(n):.1f} m, {arena.max_steps(n)} steps")
    print(f"{table.num_rows} scenarios -> {args.out}")


if __name__ == "__main__":
    main()
