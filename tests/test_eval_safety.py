"""The run-time safety filter (multinav.evaluation.safety) against brute force and closed forms."""

import numpy as np
import pytest

from multinav.evaluation.safety import SafetyFilter
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import Scenario

MODEL, FOOTPRINT = BicycleModel(), Footprint()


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
