"""Episode tables: one Parquet row per closed-loop episode, written by the ``evaluate`` stage.

Schema (``EPISODE_SCHEMA``); N = n_vehicles, M = n_obstacles, T = steps:

======================  ===============================  ==========================================
column                  type                             meaning
======================  ===============================  ==========================================
id                      string                           the scenario's id in the test table
combination             string                           ``v{N}_o{M}``
n_vehicles              int32                            N
n_obstacles             int32                            M
steps                   int32                            T, the episode length
stopped                 bool                             ended by the stop rule (else by max_steps)
targets                 list<fixed_size_list<f64>[3]>    N rows ``[x*, y*, psi*]``
obstacles               list<fixed_size_list<f64>[3]>    M rows ``[x, y, r]``
states                  list<fixed_size_list<f64>[4]>    (T + 1) N rows ``[x, y, psi, v]``, time-major
controls                list<fixed_size_list<f64>[2]>    T N rows ``[pedal, steering]``, time-major
reached                 list<bool>                       N, final state within the goal tolerances
collided                list<bool>                       N, ever in contact with a vehicle or disc
success                 list<bool>                       N, reached and never collided
distance                list<f64>                        N, metres travelled
settle_steps            list<int32>                      N, first state from which it stays still
vehicle_onsets          int32                            collisions (rising edges) between vehicles
obstacle_onsets         int32                            collisions between vehicles and discs
independent_steps       int32, nullable                  T of the run without vehicle-vehicle edges
independent_success     list<bool>, nullable             N, in that run: reached, never hit a disc
independent_settle      list<int32>, nullable            N, settle steps in that run
======================  ===============================  ==========================================

Row ``k`` of ``states`` for time t and vehicle i is ``k = t N + i``; :func:`episode_states`
reshapes it to (T + 1, N, 4). The metric definitions are in :mod:`multinav.evaluation.metrics`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from multinav.evaluation.closed_loop import Rollouts
from multinav.evaluation.metrics import EpisodeMetrics
from multinav.files import atomic_write
from multinav.world.batch import SceneBatch
from multinav.world.combinations import combination_key


def _rows(width: int) -> pa.DataType:
    return pa.list_(pa.list_(pa.float64(), width))


EPISODE_SCHEMA = pa.schema(
    [
        ("id", pa.string()),
        ("combination", pa.string()),
        ("n_vehicles", pa.int32()),
        ("n_obstacles", pa.int32()),
        ("steps", pa.int32()),
        ("stopped", pa.bool_()),
        ("targets", _rows(3)),
        ("obstacles", _rows(3)),
        ("states", _rows(4)),
        ("controls", _rows(2)),
        ("reached", pa.list_(pa.bool_())),
        ("collided", pa.list_(pa.bool_())),
        ("success", pa.list_(pa.bool_())),
        ("distance", pa.list_(pa.float64())),
        ("settle_steps", pa.list_(pa.int32())),
        ("vehicle_onsets", pa.int32()),
        ("obstacle_onsets", pa.int32()),
        ("independent_steps", pa.int32()),
        ("independent_success", pa.list_(pa.bool_())),
        ("independent_settle", pa.list_(pa.int32())),
    ]
)


def _ragged(chunks: Sequence[np.ndarray], width: int | None, dtype: pa.DataType) -> pa.Array:
    """A list column from per-row arrays (rows, width) or (rows,), built without Python rows."""
    lengths = np.array([len(c) for c in chunks], dtype=np.int32)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
    flat = np.concatenate(chunks) if chunks else np.zeros((0,) + ((width,) if width else ()))
    if width is None:
        values = pa.array(flat, type=dtype)
    else:
        values = pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1), type=dtype), width)
    return pa.ListArray.from_arrays(pa.array(offsets), values)


def episodes_table(
    ids: Sequence[str],
    rollouts: Rollouts,
    metrics: EpisodeMetrics,
    independent: tuple[np.ndarray, Rollouts, EpisodeMetrics] | None = None,
) -> pa.Table:
    """Rows for episodes whose scenes all have N real vehicles and M discs, no padding.

    ``independent`` = (rows, rollouts, metrics) of the run without vehicle-vehicle edges for the
    episodes ``rows``; the independent columns of the other episodes are null.
    """
    scenes = rollouts.scenes
    e, n = scenes.vehicle_mask.shape
    m = scenes.obstacle_mask.shape[1]
    if len(ids) != e or not scenes.vehicle_mask.all() or not scenes.obstacle_mask.all():
        raise ValueError("episodes_table needs one id per episode and no padded slots")
    steps = rollouts.steps
    states = [rollouts.states[k, : steps[k] + 1].reshape(-1, 4) for k in range(e)]
    controls = [rollouts.controls[k, : steps[k]].reshape(-1, 2) for k in range(e)]
    per_vehicle = lambda a: [a[k] for k in range(e)]  # noqa: E731
    cols = {
        "id": pa.array(list(ids), pa.string()),
        "combination": pa.array([combination_key(n, m)] * e, pa.string()),
        "n_vehicles": pa.array(np.full(e, n, np.int32)),
        "n_obstacles": pa.array(np.full(e, m, np.int32)),
        "steps": pa.array(steps.astype(np.int32)),
        "stopped": pa.array(rollouts.stopped),
        "targets": _ragged(per_vehicle(scenes.targets), 3, pa.float64()),
        "obstacles": _ragged(per_vehicle(scenes.obstacles), 3, pa.float64()),
        "states": _ragged(states, 4, pa.float64()),
        "controls": _ragged(controls, 2, pa.float64()),
        "reached": _ragged(per_vehicle(metrics.reached), None, pa.bool_()),
        "collided": _ragged(per_vehicle(metrics.collided), None, pa.bool_()),
        "success": _ragged(per_vehicle(metrics.success), None, pa.bool_()),
        "distance": _ragged(per_vehicle(metrics.distance), None, pa.float64()),
        "settle_steps": _ragged(per_vehicle(metrics.settle_steps.astype(np.int32)), None, pa.int32()),
        "vehicle_onsets": pa.array(metrics.vehicle_onsets.astype(np.int32)),
        "obstacle_onsets": pa.array(metrics.obstacle_onsets.astype(np.int32)),
    }
    ind_steps = [None] * e
    ind_success: list = [None] * e
    ind_settle: list = [None] * e
    if independent is not None:
        rows, ind_roll, ind = independent
        for k, row in enumerate(np.asarray(rows, int)):
            ind_steps[row] = int(ind_roll.steps[k])
            ind_success[row] = ind.alone_success[k].tolist()
            ind_settle[row] = ind.settle_steps[k].tolist()
    cols["independent_steps"] = pa.array(ind_steps, pa.int32())
    cols["independent_success"] = pa.array(ind_success, pa.list_(pa.bool_()))
    cols["independent_settle"] = pa.array(ind_settle, pa.list_(pa.int32()))
    return pa.table(cols, schema=EPISODE_SCHEMA)


def write_episodes(table: pa.Table, path: str | Path) -> None:
    """Write atomically (temporary file, then rename)."""
    atomic_write(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"))


def read_episodes(path: str | Path) -> pa.Table:
    """Read an episode table (a file, or a folder of them), checking its schema."""
    table = pq.read_table(path)
    if not table.schema.equals(EPISODE_SCHEMA, check_metadata=False):
        raise ValueError(f"{path}: not an episode table (schema differs from EPISODE_SCHEMA)")
    return table


def episode_states(table: pa.Table, row: int) -> np.ndarray:
    """The state history (T + 1, N, 4) of episode ``row``."""
    n = table["n_vehicles"][row].as_py()
    return np.asarray(table["states"][row].as_py(), float).reshape(-1, n, 4)


def rollouts_from_table(table: pa.Table, max_steps: int | None = None) -> Rollouts:
    """Rebuild :class:`Rollouts` (padded and frozen, as the simulator returns them)."""
    cols = table.select(["n_vehicles", "n_obstacles", "steps", "stopped"]).to_pydict()
    e = table.num_rows
    n, m = max(cols["n_vehicles"]), max(cols["n_obstacles"])
    steps = np.asarray(cols["steps"])
    t_max = max_steps or int(steps.max())
    states = np.zeros((e, t_max + 1, n, 4))
    controls = np.zeros((e, t_max, n, 2))
    targets, obstacles = np.zeros((e, n, 3)), np.zeros((e, m, 3))
    for k in range(e):
        nv, no, t = cols["n_vehicles"][k], cols["n_obstacles"][k], steps[k]
        hist = episode_states(table, k)
        states[k, : t + 1, :nv] = hist
        states[k, t + 1 :, :nv] = hist[-1]
        controls[k, :t, :nv] = np.asarray(table["controls"][k].as_py(), float).reshape(t, nv, 2)
        targets[k, :nv] = np.asarray(table["targets"][k].as_py(), float).reshape(nv, 3)
        obstacles[k, :no] = np.asarray(table["obstacles"][k].as_py(), float).reshape(no, 3)
    nv = np.asarray(cols["n_vehicles"])[:, None]
    no = np.asarray(cols["n_obstacles"])[:, None]
    scenes = SceneBatch(states[:, 0].copy(), targets, np.arange(n) < nv, obstacles, np.arange(m) < no)
    return Rollouts(states, controls, steps, np.asarray(cols["stopped"]), scenes)
