"""The report's failure breakdown: shares of vehicles that reached / collided, pooled by vehicle
count from episode tables of hand-made episodes with known outcomes."""

import math

import numpy as np

from multinav.evaluation.closed_loop import Rollouts
from multinav.evaluation.episodes import episodes_table, write_episodes
from multinav.evaluation.metrics import episode_metrics
from multinav.reporting.failures import failure_breakdown, failure_table
from multinav.world.batch import SceneBatch


def _straight(x0, dx, y, psi, t1=41):
    return np.column_stack([x0 + dx * np.arange(t1), np.full(t1, y), np.full(t1, psi)])


def _table(paths, targets, discs, ids):
    paths = np.asarray(paths, float)
    e, t1, n, _ = paths.shape
    states = np.concatenate([paths, np.zeros((e, t1, n, 1))], -1)
    discs = np.asarray(discs, float).reshape(e, -1, 3)
    scenes = SceneBatch(states[:, 0].copy(), np.asarray(targets, float), np.ones((e, n), bool), discs,
                        np.ones(discs.shape[:2], bool))  # fmt: skip
    rollouts = Rollouts(states, np.zeros((e, t1 - 1, n, 2)), np.full(e, t1 - 1), np.ones(e, bool), scenes)
    return episodes_table(ids, rollouts, episode_metrics(rollouts))


def test_shares_pool_the_files_of_a_vehicle_count(tmp_path):
    # head-on: both reach their goals but collide; into the disc: car 0 reaches and collides, car 1
    # waits at its goal; apart: neither reaches, neither collides -> 4/6 reached, 3/6 collided.
    head_on = np.stack([_straight(-10, 0.5, 0, 0), _straight(10, -0.5, 0, math.pi)], 1)
    into_disc = np.stack([_straight(0, 0.5, 0, 0), _straight(0, 0.0, 30, 0)], 1)
    apart = np.stack([_straight(0, 0.5, 0, 0), _straight(0, 0.5, 20, 0)], 1)
    targets = [[[10, 0, 0], [-10, 0, math.pi]], [[20, 0, 0], [0, 30, 0]], [[50, 50, 0], [50, 60, 0]]]
    discs = [[[0, 50, 1]], [[10, 0, 1]], [[0, -50, 1]]]
    two = _table(np.stack([head_on, into_disc, apart]), targets, discs, ["a", "b", "c"])
    write_episodes(two.slice(0, 2), tmp_path / "agnn" / "v2_o1.parquet")
    write_episodes(two.slice(2), tmp_path / "agnn" / "v2_o2.parquet")  # another file, same group
    alone = _table(_straight(0, 0.25, 0, 0)[None, :, None], [[[10, 0, 0]]], np.zeros((1, 0, 3)), ["d"])
    write_episodes(alone, tmp_path / "agnn" / "v1_o0.parquet")

    out = failure_breakdown(tmp_path, ["agnn", "mlp"])  # mlp has no episodes: left out
    assert list(out) == ["agnn"] and list(out["agnn"]) == ["1", "2"]
    two_cars = out["agnn"]["2"]
    assert two_cars["vehicles"] == 6
    assert (two_cars["reached"], two_cars["collided"], two_cars["success"]) == (4 / 6, 3 / 6, 1 / 6)
    assert out["agnn"]["1"] == {"vehicles": 1, "reached": 1.0, "collided": 0.0, "success": 1.0}
    table = failure_table(out)
    assert table.splitlines()[0] == "| vehicles | A-GNN |"
    assert "| 1 | 1.000 / 0.000 |" in table and "| 2 | 0.667 / 0.500 |" in table
    assert "| 3 |" not in table
