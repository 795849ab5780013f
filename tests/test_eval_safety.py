"""The run-time safety filter (multinav.evaluation.safety) against brute force and closed forms."""

import numpy as np
import pytest

from multinav.evaluation.safety import SafetyFilter, pulled_targets
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import Scenario

MODEL, FOOTPRINT = BicycleModel.default(), Footprint.default()


class Fixed:
    """A policy that proposes given controls (B, N, 2)."""

    def __init__(self, controls):
        self.controls = np.asarray(controls, dtype=float)

    def __call__(self, batch):
        return self.controls[: batch.states.shape[0], : batch.states.shape[1]]


def _scene(starts, obstacles=()):
    starts = np.asarray(starts, dtype=float)
    targets = np.zeros((len(starts), 3))
    return Scenario(starts, targets, np.asarray(obstacles, dtype=float).reshape(-1, 3))


def _brute_clearance(batch, proposal, b, i, control, horizon, radius):
    """min over steps 1..h of the gaps of vehicle i under ``control`` held, the others under
    their proposals held, in plain loops over model.step."""
    n = int(batch.vehicle_mask[b].sum())
    states = [batch.states[b, j].copy() for j in range(n)]
    best = np.inf
    for _ in range(horizon):
        states = [MODEL.step(states[j], control if j == i else proposal[b, j]) for j in range(n)]
        for j in range(n):
            if j != i:
                best = min(best, np.hypot(*(states[i][:2] - states[j][:2])) - 2 * radius)
        for o in range(int(batch.obstacle_mask[b].sum())):
            cx, cy, rho = batch.obstacles[b, o]
            best = min(best, np.hypot(states[i][0] - cx, states[i][1] - cy) - rho - radius)
    return best


def test_clearances_match_brute_force_and_padded_slots_count_for_nothing():
    rng = np.random.default_rng(0)
    scenes = [_scene(np.column_stack([rng.uniform(-6, 6, (3, 2)), rng.uniform(-3, 3, 3), rng.uniform(0, 4, 3)]),
                     [[1.0, 2.0, 1.5], [-3.0, 0.0, 1.0]]),
              _scene(np.column_stack([rng.uniform(-6, 6, (2, 2)), rng.uniform(-3, 3, 2), rng.uniform(0, 4, 2)]),
                     [[0.0, -2.0, 2.0]])]  # fmt: skip
    batch = SceneBatch.from_scenarios(scenes)  # scene 1 has a padded vehicle and a padded obstacle slot
    proposal = MODEL.clip_control(rng.uniform(-1, 1, (2, 3, 2)))
    shield = SafetyFilter(Fixed(proposal), MODEL, FOOTPRINT, horizon=4)
    cands, g = shield.clearances(batch, proposal)
    assert cands.shape == (2, 3, 18, 2) and np.array_equal(cands[:, :, 0], proposal)
    for b in range(2):
        for i in range(int(batch.vehicle_mask[b].sum())):
            for c in range(18):
                want = _brute_clearance(batch, proposal, b, i, cands[b, i, c], 4, shield.radius)
                assert g[b, i, c] == pytest.approx(want, abs=1e-9)
    assert shield.radius == pytest.approx(np.hypot(1.25, 0.5))


def test_a_proposal_that_keeps_its_margin_passes_unchanged():
    far = _scene([[0.0, 0.0, 0.0, 3.0], [0.0, 60.0, 0.0, 3.0]], [[0.0, -40.0, 2.0]])
    proposal = np.array([[[0.7, 0.3], [1.0, -0.2]]])
    out = SafetyFilter(Fixed(proposal), MODEL, FOOTPRINT, horizon=5)(SceneBatch.from_scenarios([far]))
    assert np.array_equal(out, proposal)


def test_head_on_vehicles_take_the_candidate_of_largest_clearance():
    # two vehicles 10 m apart driving at each other at 5 m/s, both proposing full pedal straight on
    scene = _scene([[-5.0, 0.0, 0.0, 5.0], [5.0, 0.0, np.pi, 5.0]])
    proposal = np.array([[[1.0, 0.0], [1.0, 0.0]]])
    batch = SceneBatch.from_scenarios([scene])
    shield = SafetyFilter(Fixed(proposal), MODEL, FOOTPRINT, horizon=5)
    cands, g = shield.clearances(batch, proposal)
    assert (g[0, :, 0] < 0).all()  # straight on, they would meet within a second
    out = shield(batch)
    for i in range(2):
        chosen = next(c for c in range(18) if np.array_equal(cands[0, i, c], out[0, i]))
        assert g[0, i, chosen] == g[0, i].max() > g[0, i, 0]
    assert not np.array_equal(out, proposal)
    # a margin makes a safe proposal unsafe: 30 m apart, straight on, 5 steps at most 13 m closer
    apart = SceneBatch.from_scenarios([_scene([[-15.0, 0.0, 0.0, 5.0], [15.0, 0.0, np.pi, 5.0]])])
    assert np.array_equal(SafetyFilter(Fixed(proposal), MODEL, FOOTPRINT, horizon=5)(apart), proposal)
    assert not np.array_equal(SafetyFilter(Fixed(proposal), MODEL, FOOTPRINT, horizon=5, margin=30.0)(apart),
                              proposal)  # fmt: skip


def test_more_passes_end_where_each_vehicle_keeps_its_margin_or_has_no_better_candidate():
    # a crowd heading for its centre: the first pass decides against proposals that later change
    rng = np.random.default_rng(1)
    angle = np.linspace(0, 2 * np.pi, 8, endpoint=False) + rng.uniform(-0.2, 0.2, 8)
    starts = np.column_stack([7 * np.cos(angle), 7 * np.sin(angle), angle + np.pi, np.full(8, 4.0)])
    batch = SceneBatch.from_scenarios([_scene(starts, [[0.0, 0.0, 1.0]])])
    proposal = np.tile([1.0, 0.0], (1, 8, 1))
    one = SafetyFilter(Fixed(proposal), MODEL, FOOTPRINT, horizon=5, passes=1)
    many = SafetyFilter(Fixed(proposal), MODEL, FOOTPRINT, horizon=5, passes=50)
    first, final = one(batch), many(batch)
    assert not np.array_equal(first, final)  # later rounds revised the first decisions
    assert 1 < many.rounds < 50  # and came to rest (a crowd may also keep cycling: passes bounds it)
    cands = many.candidates(proposal)
    for i in range(8):  # brute force against the others' final controls
        own = _brute_clearance(batch, final, 0, i, final[0, i], 5, many.radius)
        best = max(_brute_clearance(batch, final, 0, i, c, 5, many.radius) for c in cands[0, i])
        assert own >= 0.0 or own == pytest.approx(best, abs=1e-9), i


def test_the_horizon_and_passes_are_one_at_least():
    for bad in ({"horizon": 0}, {"passes": 0}):
        with pytest.raises(ValueError, match="at least 1"):
            SafetyFilter(Fixed(np.zeros((1, 1, 2))), MODEL, FOOTPRINT, **bad)


class Recording(Fixed):
    """``Fixed`` that keeps the batch it was called with."""

    def __call__(self, batch):
        self.seen = batch
        return super().__call__(batch)


def test_the_goal_horizon_pulls_far_targets_onto_the_line_to_them():
    near_far = _scene([[0.0, 0.0, 0.3, 2.0], [10.0, 0.0, 0.0, 0.0]])
    near_far.targets[:] = [[6.0, 8.0, 1.0], [10.0, -50.0, 2.0]]  # 10 m and 50 m away
    lone = _scene([[0.0, 0.0, 0.0, 0.0]])
    lone.targets[:] = [[0.0, 40.0, -1.0]]
    batch = SceneBatch.from_scenarios([near_far, lone])  # scene 1 has a padded vehicle slot
    seen = pulled_targets(batch, 30.0)
    np.testing.assert_array_equal(seen.targets[0, 0], [6.0, 8.0, 1.0])  # within reach: as it is
    np.testing.assert_allclose(seen.targets[0, 1], [10.0, -30.0, -np.pi / 2])  # 30 m toward it, heading along
    np.testing.assert_allclose(seen.targets[1, 0], [0.0, 30.0, np.pi / 2])
    np.testing.assert_array_equal(seen.targets[1, 1], batch.targets[1, 1])  # the padded slot
    assert np.array_equal(seen.states, batch.states) and pulled_targets(batch, 60.0) is batch
    policy = Recording(np.zeros((2, 2, 2)))
    SafetyFilter(policy, MODEL, FOOTPRINT, goal_horizon=30.0)(batch)
    np.testing.assert_array_equal(policy.seen.targets, seen.targets)  # what the policy behind it sees


def test_the_speed_cap_keeps_every_next_speed_within_it():
    rng = np.random.default_rng(3)
    starts = np.column_stack([rng.uniform(-40, 40, (12, 2)), rng.uniform(-3, 3, 12), rng.uniform(-12, 12, 12)])
    batch = SceneBatch.from_scenarios([_scene(starts)])
    proposal = MODEL.clip_control(rng.uniform(-1, 1, (1, 12, 2)))
    capped = SafetyFilter(Fixed(proposal), MODEL, FOOTPRINT, max_speed=6.0)
    out = capped(batch)
    nxt = MODEL.step(batch.states[0], out[0])[:, 3]
    below = np.abs(MODEL.velocity_decay * starts[:, 3]) <= 6.0 + MODEL.pedal_max * MODEL.pedal_gain * MODEL.dt
    assert (np.abs(nxt[below]) <= 6.0 + 1e-9).all() and below.sum() >= 6
    np.testing.assert_array_equal(out[0, ~below, 0], -np.sign(starts[~below, 3]) * MODEL.pedal_max)  # full brake
    free = np.abs(MODEL.step(batch.states[0], proposal[0])[:, 3]) <= 6.0
    np.testing.assert_array_equal(out[0, free], proposal[0, free])  # within the cap: untouched
    np.testing.assert_array_equal(out[..., 1], proposal[..., 1])  # steering is not the cap's
    assert not np.array_equal(out, proposal)
    with pytest.raises(ValueError, match="max_speed must be > 0"):
        SafetyFilter(Fixed(proposal), MODEL, FOOTPRINT, max_speed=0.0)


def test_the_filter_keys_reach_the_closed_loop():
    # scale.safety_filter.max_speed and goal_horizon through evaluate_controller, the stages' path
    from multinav.data.scenario_sets import draw_split
    from multinav.evaluation.controllers import evaluate_controller
    from multinav.params import Combination, EvaluateParams, LayoutParams, SafetyFilterParams, WorldParams

    rows = list(draw_split("test", [Combination(vehicles=3, obstacles=0, scenarios=4)], 0, LayoutParams()))
    cfg = EvaluateParams(max_steps=60, batch_size=4, n_jobs=1, step_efficiency=False)
    peak = {}
    for name, extra in (("plain", {}), ("capped", {"max_speed": 2.0}), ("near", {"goal_horizon": 5.0})):
        safety = SafetyFilterParams(enabled=True, **extra)
        (result,) = evaluate_controller("original", None, cfg, WorldParams(), rows, safety=safety)
        states = np.concatenate([np.asarray(s).reshape(-1, 4) for s in result.episodes["states"].to_pylist()])
        peak[name] = np.abs(states[:, 3]).max()
    assert peak["capped"] <= 2.0 + 1e-9 < peak["plain"]
    assert peak["near"] != peak["plain"]
