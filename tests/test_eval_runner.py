"""The per-combination runner and the episode table."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from multinav.evaluation.closed_loop import ChunkedPolicy, chunked, rollout
from multinav.evaluation.controllers import load_controller
from multinav.evaluation.episodes import (
    episode_states,
    read_episodes,
    rollouts_from_table,
    write_episodes,
)
from multinav.evaluation.metrics import episode_metrics, summarize
from multinav.evaluation.policies import GoalSeekingPolicy
from multinav.evaluation.runner import evaluate_policy, select_scenarios
from multinav.params import EvaluateParams, LayoutParams, WorldParams
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import sample_scenario

MODEL, FP = BicycleModel.default(), Footprint.default()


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
    return EvaluateParams(**{"max_steps": 80, **kw})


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


class Sizes:
    """Goal seeking that records the batch size of every call."""

    def __init__(self):
        self.sizes = []

    def __call__(self, batch):
        self.sizes.append(batch.size)
        return GoalSeekingPolicy()(batch)


def test_chunked_policy_splits_calls_and_keeps_scene_order(rows):
    batch = SceneBatch.from_scenarios([r[2] for r in rows])  # 18 scenes, 1-3 vehicles, padded to 3
    inner = Sizes()
    out = ChunkedPolicy(inner, 5)(batch)
    assert inner.sizes == [5, 5, 5, 3]
    np.testing.assert_array_equal(out, GoalSeekingPolicy()(batch))
    # each scene's controls are those of the scene alone, in the batch's order
    for k, (_, _, sc) in enumerate(rows):
        alone = GoalSeekingPolicy()(SceneBatch.from_scenarios([sc]))[0]
        np.testing.assert_array_equal(out[k, : sc.n_vehicles], alone)
        assert not out[k, sc.n_vehicles :].any()


def test_chunked_model_controls_equal_one_call_to_rounding(rows):
    policy, alone = load_controller("original", None, WorldParams())
    batch = SceneBatch.from_scenarios([r[2] for r in rows])
    for p in (policy, alone):
        whole = p(batch)
        np.testing.assert_allclose(ChunkedPolicy(p, 4)(batch), whole, rtol=1e-5, atol=1e-5)  # float32 forward
        np.testing.assert_allclose(ChunkedPolicy(p, 1)(batch), whole, rtol=1e-5, atol=1e-5)


class Stateful:
    def start_episodes(self, batch):
        pass

    def __call__(self, batch):
        return GoalSeekingPolicy()(batch)


def test_stateful_policies_are_not_chunked_and_bad_settings_are_rejected():
    s = Stateful()
    assert chunked(s, 4) is s
    with pytest.raises(ValueError, match="stateful"):
        ChunkedPolicy(s, 4)
    with pytest.raises(ValueError, match="at least 1"):
        ChunkedPolicy(GoalSeekingPolicy(), 0)
    assert isinstance(chunked(GoalSeekingPolicy(), 4), ChunkedPolicy)
    assert isinstance(chunked(GoalSeekingPolicy(), None), GoalSeekingPolicy)
    for bad in ({"n_jobs": 0}, {"n_jobs": -2}, {"chunk_scenes": 0}):
        with pytest.raises(ValueError):
            EvaluateParams(**bad)
    assert EvaluateParams(n_jobs=-1, chunk_scenes=None).n_jobs == -1


def _same(a, b):
    assert [r.key for r in a] == [r.key for r in b]
    for x, y in zip(a, b):
        assert x.summary == y.summary
        assert x.episodes.equals(y.episodes)


def test_chunked_and_parallel_evaluation_equal_the_plain_one(rows):
    """Mixed counts, batches straddling combinations, step-efficiency runs: same results, same order."""
    joint, free = Yielding(), GoalSeekingPolicy()
    plain = list(evaluate_policy(joint, rows, _cfg(batch_size=5, chunk_scenes=None), MODEL, FP, free))
    assert any(r.summary["step_efficiency"] is not None for r in plain if not r.key.startswith("v1_"))
    _same(list(evaluate_policy(joint, rows, _cfg(batch_size=5, chunk_scenes=2), MODEL, FP, free)), plain)
    # worker processes (policies from the package, so the workers can unpickle them)
    seq = list(evaluate_policy(free, rows, _cfg(batch_size=4, chunk_scenes=None), MODEL, FP, free))
    done = []
    par = evaluate_policy(free, rows, _cfg(batch_size=4, chunk_scenes=3, n_jobs=2), MODEL, FP, free, done.append)
    _same(list(par), seq)
    assert done == [4, 4, 4, 4, 2]


def test_chunked_model_evaluation_equals_the_unchunked_one(rows):
    policy, alone = load_controller("original", None, WorldParams())
    a = list(evaluate_policy(policy, rows, _cfg(max_steps=60, chunk_scenes=None), MODEL, FP, alone))
    b = list(evaluate_policy(policy, rows, _cfg(max_steps=60, chunk_scenes=4), MODEL, FP, alone))
    assert [r.key for r in a] == [r.key for r in b]
    for x, y in zip(a, b):
        for col in ("id", "steps", "stopped", "success", "settle_steps", "vehicle_onsets", "obstacle_onsets"):
            assert x.episodes[col].equals(y.episodes[col]), col
        for k, v in x.summary.items():
            # a chunk of one combination runs the dense layout: float32 rounding differs, outcomes do not
            assert y.summary[k] == (v if not isinstance(v, float) else pytest.approx(v, rel=1e-6)), k
