"""The per-combination runner and the episode table."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from multinav.config import EvaluateParams, LayoutParams
from multinav.evaluation.closed_loop import rollout
from multinav.evaluation.episodes import (
    episode_states,
    read_episodes,
    rollouts_from_table,
    write_episodes,
)
from multinav.evaluation.metrics import episode_metrics, summarize
from multinav.evaluation.policies import GoalSeekingPolicy
from multinav.evaluation.runner import evaluate_policy, select_scenarios
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import sample_scenario

MODEL, FP = BicycleModel(), Footprint()


@pytest.fixture(scope="module")
def rows():
    out = []
    layout = LayoutParams()
    for n, m, count in [(2, 1, 5), (1, 0, 4), (3, 2, 6), (1, 2, 3)]:
        for k in range(count):
            rng = np.random.default_rng([n, m, k])
            sc = sample_scenario(rng, n, m, layout, collision_mode=True, placement="test")
            out.append((f"test-v{n}_o{m}-{k:06d}", k, sc))
    return out


def _cfg(**kw):
    return EvaluateParams(max_steps=80, **kw)


def test_selection_orders_filters_and_rejects_bad_requests(rows):
    groups = select_scenarios(rows)
    assert list(groups) == ["v1_o0", "v1_o2", "v2_o1", "v3_o2"]
    sel = select_scenarios(rows, ["v3_o2", "v1_o0"], 2)
    assert list(sel) == ["v1_o0", "v3_o2"]
    assert [r[0] for r in sel["v3_o2"]] == ["test-v3_o2-000000", "test-v3_o2-000001"]
    with pytest.raises(ValueError, match="v4_o0"):
        select_scenarios(rows, ["v4_o0"])
    with pytest.raises(ValueError, match=r"v1_o2 \(3\)"):
        select_scenarios(rows, None, 4)


def test_batches_that_straddle_combinations_give_the_same_results(rows):
    policy = GoalSeekingPolicy()
    small = list(evaluate_policy(policy, rows, _cfg(batch_size=4), MODEL, FP, policy))
    whole = list(evaluate_policy(policy, rows, _cfg(batch_size=1000), MODEL, FP, policy))
    assert [r.key for r in small] == [r.key for r in whole] == list(select_scenarios(rows))
    for a, b in zip(small, whole):
        assert a.summary == b.summary
        assert a.episodes.equals(b.episodes)
    # ... and equal a direct rollout of each combination on its own
    for res in whole:
        group = select_scenarios(rows)[res.key]
        direct = rollout(policy, SceneBatch.from_scenarios([r[2] for r in group]), MODEL, 80)
        m = episode_metrics(direct)
        assert res.summary == summarize(m, m)
        assert res.episodes["id"].to_pylist() == [r[0] for r in group]


class Yielding:
    """Goal seeking, but a vehicle brakes while another real vehicle is within 6 m ahead of it."""

    def __call__(self, batch):
        u = GoalSeekingPolicy()(batch)
        pos, psi = batch.states[..., :2], batch.states[..., 2]
        rel = pos[:, None, :, :] - pos[:, :, None, :]  # [b, i, j] = p_j - p_i
        ahead = rel[..., 0] * np.cos(psi)[..., None] + rel[..., 1] * np.sin(psi)[..., None]
        near = (np.linalg.norm(rel, axis=-1) < 6) & (ahead > 0) & batch.vehicle_mask[:, None, :]
        brake = near.any(-1)
        u[..., 0] = np.where(brake & batch.vehicle_mask, -0.5, u[..., 0])
        return u


def test_independent_run_only_where_step_efficiency_uses_it(rows):
    joint_policy, free = Yielding(), GoalSeekingPolicy()
    results = {r.key: r for r in evaluate_policy(joint_policy, rows, _cfg(), MODEL, FP, free)}
    for key, group in select_scenarios(rows).items():
        batch = SceneBatch.from_scenarios([r[2] for r in group])
        jm = episode_metrics(rollout(joint_policy, batch, MODEL, 80))
        im = episode_metrics(rollout(free, batch, MODEL, 80))
        res = results[key]
        assert res.summary == summarize(jm, im)  # as if the independent run covered everything
        ran = res.episodes["independent_steps"].is_valid().to_numpy(zero_copy_only=False)
        np.testing.assert_array_equal(ran, jm.all_success)
        settle = res.episodes["independent_settle"].to_pylist()
        for k in np.flatnonzero(ran):
            assert settle[k] == im.settle_steps[k].tolist()
    multi = [r.summary["step_efficiency"] for k, r in results.items() if not k.startswith("v1_")]
    assert any(eff is not None for eff in multi)  # a multi-vehicle episode went through the mapping


def test_episode_table_round_trip(rows, tmp_path):
    policy = GoalSeekingPolicy()
    results = list(evaluate_policy(policy, rows, _cfg(step_efficiency=False), MODEL, FP))
    for res in results:
        write_episodes(res.episodes, tmp_path / f"{res.key}.parquet")
    table = read_episodes(tmp_path)
    assert table.num_rows == len(rows)
    assert table["independent_steps"].null_count == len(rows)
    for res in results:
        part = read_episodes(tmp_path / f"{res.key}.parquet")
        back = rollouts_from_table(part, max_steps=80)
        m = episode_metrics(back)
        assert summarize(m) == res.summary
        assert part["success"].to_pylist() == [list(r) for r in m.success]
        assert part["settle_steps"].to_pylist() == [list(r) for r in m.settle_steps]
        first = episode_states(part, 0)
        assert first.shape == (part["steps"][0].as_py() + 1, part["n_vehicles"][0].as_py(), 4)


def test_reading_a_foreign_table_is_an_error(tmp_path):
    pq.write_table(pa.table({"id": ["x"]}), tmp_path / "x.parquet")
    with pytest.raises(ValueError, match="not an episode table"):
        read_episodes(tmp_path / "x.parquet")
