"""The batched simulator against a one-scene-at-a-time reference loop written independently."""

import math

import numpy as np
import pytest

from multinav.evaluation.closed_loop import rollout
from multinav.evaluation.policies import GoalSeekingPolicy
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.scenarios import Scenario
from multinav.world.stopping import StopRule

MODEL = BicycleModel.default()


class CrowdAwarePolicy:
    """Goal seeking plus a push away from the nearest other real vehicle and obstacle.

    It reads other vehicles and obstacles, so padding that leaked into a scene would change its
    controls, and it writes NaN into padded rows, which the simulator must ignore.
    """

    def __init__(self):
        self.base = GoalSeekingPolicy()

    def __call__(self, batch: SceneBatch) -> np.ndarray:
        u = self.base(batch)
        pos = batch.states[..., :2]
        gap = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
        n = gap.shape[1]
        gap = np.where(np.eye(n, dtype=bool) | ~batch.vehicle_mask[:, None, :], np.inf, gap)
        near = gap.min(-1)
        if batch.obstacles.shape[1]:
            og = np.linalg.norm(pos[:, :, None] - batch.obstacles[:, None, :, :2], axis=-1)
            og = np.where(batch.obstacle_mask[:, None, :], og - batch.obstacles[:, None, :, 2], np.inf)
            near = np.minimum(near, og.min(-1))
        u = u.copy()
        u[..., 0] -= np.where(near < 6.0, 0.5, 0.0)
        u[..., 1] += np.where(near < 6.0, 0.3, 0.0)
        return np.where(batch.vehicle_mask[..., None], u, np.nan)


def _scenes(rng, counts):
    out = []
    for n, m in counts:
        starts = np.column_stack(
            [rng.uniform(-15, 15, (n, 2)), rng.uniform(-math.pi, math.pi, n), np.zeros(n)]
        )
        targets = np.column_stack([rng.uniform(-20, 20, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
        obstacles = np.column_stack([rng.uniform(-15, 15, (m, 2)), rng.uniform(1, 3, m)])
        out.append(Scenario(starts, targets, obstacles.reshape(m, 3)))
    return out


def _reference(policy, scenario, max_steps, window, tol):
    """One scene, plain loops: the stop rule written out with math on scalars."""
    history = [scenario.starts.copy()]
    for _ in range(max_steps):
        scene = SceneBatch.from_scenarios([scenario]).with_states(history[-1][None])
        u = np.clip(policy(scene)[0], -MODEL.control_bounds, MODEL.control_bounds)
        history.append(MODEL.step(history[-1], u))
        if len(history) > window:
            last = history[-window:]
            all_still = True
            for i in range(scenario.n_vehicles):
                path = sum(math.hypot(b[i, 0] - a[i, 0], b[i, 1] - a[i, 1]) for a, b in zip(last, last[1:]))
                turn = 0.0
                for a, b in zip(last, last[1:]):
                    d = (b[i, 2] - a[i, 2]) % (2 * math.pi)
                    turn += min(d, 2 * math.pi - d)
                all_still &= path < tol and turn < 2 * tol
            if all_still:
                return np.array(history), True
    return np.array(history), False


@pytest.mark.parametrize("policy_cls", [GoalSeekingPolicy, CrowdAwarePolicy])
def test_batched_rollout_equals_one_scene_at_a_time(policy_cls):
    rng = np.random.default_rng(1)
    counts = [(1, 0), (3, 2), (2, 4), (6, 0), (1, 3), (4, 1), (2, 0), (5, 2)]
    scenarios = _scenes(rng, counts)
    policy = policy_cls()
    res = rollout(policy, SceneBatch.from_scenarios(scenarios), MODEL, max_steps=120)
    ended_early = 0
    for k, sc in enumerate(scenarios):
        ref, stopped = _reference(policy, sc, 120, 10, 0.05)
        t_e = len(ref) - 1
        assert res.steps[k] == t_e
        assert res.stopped[k] == stopped
        np.testing.assert_allclose(res.states[k, : t_e + 1, : sc.n_vehicles], ref, rtol=0, atol=1e-9)
        assert not res.states[k, :, sc.n_vehicles :].any()  # padded slots stay zero
        ended_early += stopped
    assert ended_early >= 2  # the comparison covered episodes of different lengths


def test_episode_ends_after_the_stop_window_and_freezes():
    scenario = _scenes(np.random.default_rng(2), [(2, 1)])[0]
    moving = _scenes(np.random.default_rng(3), [(3, 0)])[0]

    def idle_first(batch):
        # scene 0: no control at all (still from the start); scene 1: full pedal, full left
        u = np.zeros(batch.states.shape[:2] + (2,))
        u[:, :, :] = [1.0, 0.8]
        u[batch.targets[:, 0, 0] == scenario.targets[0, 0]] = 0.0
        return u

    res = rollout(idle_first, SceneBatch.from_scenarios([scenario, moving]), MODEL, max_steps=40)
    # 11 states s_0..s_10 are "more than 10", and the last 10 of them are all identical
    assert res.steps.tolist() == [10, 40]
    assert res.stopped.tolist() == [True, False]
    np.testing.assert_array_equal(res.states[0, 10:], np.broadcast_to(res.states[0, 10], (31, 3, 4)))
    assert not res.controls[0].any()
    np.testing.assert_array_equal(res.final_states[1], res.states[1, 40])


def test_stop_rule_needs_both_position_and_heading_still():
    rule = StopRule(window=4, tolerance=0.05)
    moved = np.array([[0.01], [0.01], [0.02]])  # path 0.04 < 0.05
    assert rule.still(moved, np.array([[0.03], [0.03], [0.03]]))[0]  # turn 0.09 < 0.1
    assert not rule.still(moved, np.array([[0.04], [0.03], [0.04]]))[0]  # turn 0.11
    assert not rule.still(moved + 0.004, np.zeros((3, 1)))[0]  # path 0.052


class Recorder:
    """A stateful policy: it remembers each scene's target and checks it after every shrink."""

    def __init__(self):
        self.keeps = []

    def start_episodes(self, batch):
        self.targets = batch.targets[:, 0].copy()

    def keep_episodes(self, rows):
        self.keeps.append(rows.copy())
        self.targets = self.targets[rows]

    def __call__(self, batch):
        np.testing.assert_array_equal(batch.targets[:, 0], self.targets)
        return GoalSeekingPolicy()(batch)


def test_stateful_policy_hooks_track_the_shrinking_batch():
    scenarios = _scenes(np.random.default_rng(4), [(1, 0), (2, 1), (1, 1), (3, 0), (2, 2)])
    rec = Recorder()
    res = rollout(rec, SceneBatch.from_scenarios(scenarios), MODEL, max_steps=150)
    assert len(rec.keeps) >= 1
    assert res.stopped.sum() >= 2


def test_bad_policies_and_arguments_are_rejected():
    batch = SceneBatch.from_scenarios(_scenes(np.random.default_rng(5), [(2, 0), (1, 1)]))
    with pytest.raises(ValueError, match="shape"):
        rollout(lambda b: np.zeros((b.size, 1)), batch, MODEL)
    with pytest.raises(ValueError, match="non-finite"):
        rollout(lambda b: np.full(b.states.shape[:2] + (2,), np.nan), batch, MODEL)
    with pytest.raises(ValueError, match="max_steps"):
        rollout(GoalSeekingPolicy(), batch, MODEL, max_steps=0)
    with pytest.raises(ValueError, match="window"):
        StopRule(window=1, tolerance=0.05)


def test_out_of_bounds_controls_are_clipped():
    batch = SceneBatch.from_scenarios(_scenes(np.random.default_rng(6), [(1, 0)]))
    res = rollout(lambda b: np.full(b.states.shape[:2] + (2,), 5.0), batch, MODEL, max_steps=3)
    np.testing.assert_array_equal(res.controls[0, :, 0], [[1.0, 0.8]] * 3)
