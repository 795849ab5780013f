"""Stage `sample`: training and test scenario layouts -> data/scenarios/{train,test}.parquet."""

from __future__ import annotations

import argparse
from pathlib import Path

from tqdm import tqdm

from multinav.data.scenario_sets import draw_split, scenarios_to_table, write_scenarios
from multinav.params import load_stage_params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--out", type=Path, default=Path("data/scenarios"))
    args = parser.parse_args()
    params = load_stage_params(args.params, "sample")
    cfg = params.sample
    for split, combos in (("train", cfg.train), ("test", cfg.test)):
        total = sum(c.scenarios for c in combos)
        rows = draw_split(split, combos, cfg.seed, cfg.layout, cfg.collision_mode)
        table = scenarios_to_table(split, tqdm(rows, total=total, desc=f"sample {split}", unit="scn"))
        write_scenarios(table, args.out / f"{split}.parquet")
        print(f"{split}: {table.num_rows} scenarios -> {args.out / f'{split}.parquet'}")


if __name__ == "__main__":
    main()
