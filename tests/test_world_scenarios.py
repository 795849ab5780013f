"""Every invariant of the samplers (ORIGINAL_IMPLEMENTATION.md section 4) over thousands of draws."""

import numpy as np
import pytest

from multinav.config import LayoutParams
from multinav.world.scenarios import (
    min_pairwise_distance,
    sample_collision_vehicles,
    sample_scenario,
)

LAYOUT = LayoutParams()


def _check(scenario, n, m, collision_mode=True):
    starts, targets, obstacles = scenario.starts, scenario.targets, scenario.obstacles
    assert starts.shape == (n, 4) and targets.shape == (n, 3) and obstacles.shape == (m, 3)
    assert np.all(starts[:, 3] == 0.0)
    assert np.all(np.abs(starts[:, 2]) <= np.pi) and np.all(np.abs(targets[:, 2]) <= np.pi)
    if n > 1:
        assert min_pairwise_distance(targets[:, :2]) >= LAYOUT.min_separation
        if collision_mode:
            assert min_pairwise_distance(starts[:, :2]) >= LAYOUT.min_separation
    if m:
        anchors = np.concatenate([starts[:, :2], targets[:, :2]])
        gap = np.linalg.norm(obstacles[:, None, :2] - anchors[None], axis=-1) - obstacles[:, 2:3]
        assert np.all(gap > LAYOUT.obstacle_clearance)
        assert np.all((obstacles[:, 2] >= 1.0) & (obstacles[:, 2] <= 3.0))


@pytest.mark.parametrize("placement", ["train", "test"])
def test_invariants_over_thousands_of_draws(placement):
    rng = np.random.default_rng(0)
    for _ in range(1500):
        n, m = int(rng.integers(1, 7)), int(rng.integers(0, 5))
        _check(sample_scenario(rng, n, m, LAYOUT, placement=placement), n, m)


def test_independent_sampler_invariants():
    rng = np.random.default_rng(1)
    for _ in range(500):
        n, m = int(rng.integers(1, 5)), int(rng.integers(0, 5))
        scenario = sample_scenario(rng, n, m, LAYOUT, collision_mode=False)
        _check(scenario, n, m, collision_mode=False)
        w = LAYOUT.normal_half_width
        assert np.all(np.abs(scenario.starts[:, :2]) <= w)


def test_collision_layout_sends_vehicles_across_the_centre():
    # Each target lies past the centre of the starts, seen from its own start.
    rng = np.random.default_rng(2)
    for _ in range(300):
        starts, targets = sample_collision_vehicles(rng, 4, LAYOUT)
        centre = starts[:, :2].mean(0)
        toward = centre - starts[:, :2]
        unit = toward / np.linalg.norm(toward, axis=1, keepdims=True)
        along = np.einsum("ij,ij->i", targets[:, :2] - centre, unit)
        assert np.all(along >= 0)
        # Starts stay within the square (plus the common shift) when no widening was needed.
        spread = starts[:, :2].max(0) - starts[:, :2].min(0)
        assert np.all(spread <= 2 * LAYOUT.start_half_width + 1e-9)


def test_obstacle_placement_sides():
    # Training obstacles fall on both sides of the route, test obstacles on its left only.
    rng = np.random.default_rng(3)
    sides = {"train": [], "test": []}
    for placement in sides:
        for _ in range(400):
            s = sample_scenario(rng, 1, 2, LAYOUT, placement=placement)
            d = s.targets[0, :2] - s.starts[0, :2]
            rel = s.obstacles[:, :2] - s.starts[0, :2]
            sides[placement].extend(np.sign(d[0] * rel[:, 1] - d[1] * rel[:, 0]))
    assert np.all(np.array(sides["test"]) > 0)
    train = np.array(sides["train"])
    assert 0.3 < (train > 0).mean() < 0.7


@pytest.mark.parametrize("n", [20, 50])
def test_large_scenes(n):
    rng = np.random.default_rng(4)
    scenario = sample_scenario(rng, n, 10, LAYOUT, placement="test")
    _check(scenario, n, 10)


def test_same_generator_state_same_scenario():
    a = sample_scenario(np.random.default_rng(7), 3, 2, LAYOUT)
    b = sample_scenario(np.random.default_rng(7), 3, 2, LAYOUT)
    for x, y in zip((a.starts, a.targets, a.obstacles), (b.starts, b.targets, b.obstacles)):
        np.testing.assert_array_equal(x, y)


def test_bad_counts():
    with pytest.raises(ValueError, match="n_vehicles"):
        sample_scenario(np.random.default_rng(0), 0, 1, LAYOUT)


def test_repair_step_leaves_paper_scale_layouts_unchanged():
    # With at most 6 vehicles whole-layout rejection succeeds long before the repair step, so the
    # original's pure rejection (repair_after=None) draws exactly the same scenes.
    pure = LayoutParams(repair_after=None)
    for seed in range(300):
        a = sample_scenario(np.random.default_rng(seed), 6, 2, LAYOUT, placement="test")
        b = sample_scenario(np.random.default_rng(seed), 6, 2, pure, placement="test")
        np.testing.assert_array_equal(a.starts, b.starts)
        np.testing.assert_array_equal(a.targets, b.targets)
