"""Scenario tables: one Parquet row per scenario.

Schema (``SCENARIO_SCHEMA``):

============  ==========================  =================================================
column        type                        meaning
============  ==========================  =================================================
id            string                      ``{split}-v{N}_o{M}-{index:06d}``, unique per file
split         string                      ``train``, ``test`` or ``mine``
n_vehicles    int32                       N
n_obstacles   int32                       M
starts        list<list<float64>[4]>      N rows ``[x, y, psi, v]`` (v = 0)
targets       list<list<float64>[3]>      N rows ``[x*, y*, psi*]``
obstacles     list<list<float64>[3]>      M rows ``[x, y, r]``
seed          uint64                      ``numpy.random.default_rng(seed)`` redraws this row
============  ==========================  =================================================

Each scenario has a generator of its own, seeded from ``(root seed, split, N, M, index)``, so a
larger profile's scenarios extend a smaller one's: the first 500 test scenarios of a combination
are the same at 500 and at 4000 per combination. Train and test use different split codes in the
seed, hence disjoint seed streams.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from multinav.files import atomic_write
from multinav.params import Combination, LayoutParams, ScaleParams
from multinav.world.combinations import combination_counts
from multinav.world.scenarios import Placement, Scenario, sample_scenario

SPLIT_CODES = {"train": 0, "test": 1, "mine": 2, "scale-fixed": 3, "scale-growing": 4}
"""Seed streams: mine is collision mining (training placement), scale-* the scale grid's arenas."""

SCENARIO_SCHEMA = pa.schema(
    [
        ("id", pa.string()),
        ("split", pa.string()),
        ("n_vehicles", pa.int32()),
        ("n_obstacles", pa.int32()),
        ("starts", pa.list_(pa.list_(pa.float64(), 4))),
        ("targets", pa.list_(pa.list_(pa.float64(), 3))),
        ("obstacles", pa.list_(pa.list_(pa.float64(), 3))),
        ("seed", pa.uint64()),
    ]
)


def scenario_seed(root_seed: int, split: str, n_vehicles: int, n_obstacles: int, index: int) -> int:
    """The 64-bit seed of one scenario; distinct splits give distinct seed streams."""
    seq = np.random.SeedSequence([root_seed, SPLIT_CODES[split], n_vehicles, n_obstacles, index])
    return int(seq.generate_state(1, np.uint64)[0])


def draw_split(
    split: str,
    combinations: Iterable[Combination],
    root_seed: int,
    layout: LayoutParams,
    collision_mode: bool = True,
    first: int = 0,
    placement: Placement | None = None,
) -> Iterator[tuple[str, int, Scenario]]:
    """Yield ``(id, seed, scenario)`` for every scenario of ``split``, combination by combination:
    ``combo.scenarios`` of each, from scenario index ``first`` on. Obstacles use the test
    placement in the ``test`` split and the training placement elsewhere, unless ``placement``
    says otherwise."""
    placement = placement or ("test" if split == "test" else "train")
    for combo in combinations:
        for index in range(first, first + combo.scenarios):
            seed = scenario_seed(root_seed, split, combo.vehicles, combo.obstacles, index)
            scenario = sample_scenario(
                np.random.default_rng(seed),
                combo.vehicles,
                combo.obstacles,
                layout,
                collision_mode=collision_mode,
                placement=placement,
            )
            yield f"{split}-{combo.key}-{index:06d}", seed, scenario


def draw_scale(scale: ScaleParams, root_seed: int, layout: LayoutParams) -> Iterator[tuple[str, int, Scenario]]:
    """Yield ``(id, seed, scenario)`` for the scale grid: per arena (split ``scale-{arena}``) and
    combination, ``scale.scenarios_per_combination`` collision-prone layouts in the arena's
    geometry (:meth:`~multinav.params.ArenaParams.layout`), test obstacle placement."""
    for name, arena in scale.arenas().items():
        for key in arena.combinations:
            vehicles, obstacles = combination_counts(key)
            combo = Combination(vehicles=vehicles, obstacles=obstacles, scenarios=scale.scenarios_per_combination)
            yield from draw_split(f"scale-{name}", [combo], root_seed, arena.layout(layout, vehicles), placement="test")


def scenario_split(scenario_id: str) -> str:
    """The split of a scenario id ``{split}-v{N}_o{M}-{index}`` (``scale-fixed-v8_o0-000003``)."""
    return scenario_id.rsplit("-", 2)[0]


def scenarios_to_table(split: str | None, rows: Iterable[tuple[str, int, Scenario]]) -> pa.Table:
    """The scenario table of ``rows``; ``split`` None takes each row's split from its id."""
    ids, seeds, scenarios = [], [], []
    for scenario_id, seed, scenario in rows:
        ids.append(scenario_id)
        seeds.append(seed)
        scenarios.append(scenario)
    return pa.table(
        {
            "id": ids,
            "split": [split] * len(ids) if split else [scenario_split(i) for i in ids],
            "n_vehicles": [s.n_vehicles for s in scenarios],
            "n_obstacles": [s.n_obstacles for s in scenarios],
            "starts": [s.starts.tolist() for s in scenarios],
            "targets": [s.targets.tolist() for s in scenarios],
            "obstacles": [s.obstacles.tolist() for s in scenarios],
            "seed": seeds,
        },
        schema=SCENARIO_SCHEMA,
    )


def write_scenarios(table: pa.Table, path: str | Path) -> None:
    """Write atomically (temporary file, then rename)."""
    atomic_write(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"))


def read_scenarios(path: str | Path) -> list[tuple[str, int, Scenario]]:
    """Read a scenario table back as ``(id, seed, Scenario)`` in file order."""
    table = pq.read_table(path)
    if not table.schema.equals(SCENARIO_SCHEMA, check_metadata=False):
        raise ValueError(f"{path}: not a scenario table (schema differs from SCENARIO_SCHEMA)")
    cols = table.to_pydict()
    out = []
    for i, scenario_id in enumerate(cols["id"]):
        obstacles = np.asarray(cols["obstacles"][i], dtype=float).reshape(-1, 3)
        out.append(
            (
                scenario_id,
                cols["seed"][i],
                Scenario(
                    starts=np.asarray(cols["starts"][i], dtype=float).reshape(-1, 4),
                    targets=np.asarray(cols["targets"][i], dtype=float).reshape(-1, 3),
                    obstacles=obstacles,
                ),
            )
        )
    return out
