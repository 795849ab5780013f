"""Every invariant of the samplers (ORIGINAL_IMPLEMENTATION.md section 4) over thousands of draws."""

import numpy as np
import pytest
from original_obstacle_rule import batch_obstacles
from scipy.stats import ks_2samp

from multinav.params import LayoutParams
from multinav.world.scenarios import (
    batch_widening,
    min_pairwise_distance,
    original_batch_obstacles,
    pairwise_distances,
    sample_collision_vehicles,
    sample_obstacles,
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


@pytest.mark.parametrize("placement, draws", [("train", 1500), ("test", 500)])  # the test rule is slower
def test_invariants_over_many_draws(placement, draws):
    rng = np.random.default_rng(0)
    for _ in range(draws):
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


def test_the_repair_step_keeps_crowded_layouts_in_their_square():
    # 12 vehicles 5 m apart in a 30 m square: whole-layout rejection takes hundreds of rounds, and
    # the square widens by 1 m every 34, so its layouts spill past the square; redrawing only the
    # vehicles that violate the separation from round 1 on succeeds before any widening
    w = LAYOUT.start_half_width
    spread = {}
    for repair_after in (1, None):
        layout = LayoutParams(scene_shift=0.0, repair_after=repair_after)
        scenes = [sample_scenario(np.random.default_rng(seed), 12, 0, layout) for seed in range(10)]
        for s in scenes:
            assert pairwise_distances(s.starts[:, :2])[np.triu_indices(12, 1)].min() >= layout.min_separation
        spread[repair_after] = max(np.abs(s.starts[:, :2]).max() for s in scenes)
    assert spread[1] <= w < w + 3.0 < spread[None]


# ------------------------------------------- test obstacles: the original's shared widening counter
def _reference_layouts(seed, n, batch, layout):
    rows = [sample_collision_vehicles(np.random.default_rng([seed, i]), n, layout) for i in range(batch)]
    return np.stack([s for s, _ in rows]), np.stack([t for _, t in rows])


def _route_distances(starts, targets, obstacles):
    """Distance of every obstacle centre to the nearest straight start-target segment."""
    a, b = starts[:, None, :, :2], targets[:, None, :, :2]  # (B, 1, N, 2)
    c = obstacles[:, :, None, :2]  # (B, M, 1, 2)
    ab = b - a
    u = np.clip(((c - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    return np.linalg.norm(a + u[..., None] * ab - c, axis=-1).min(-1).ravel()


def test_the_batch_rule_is_the_original_rule_round_for_round():
    # same generator, same draws: the package's batch rule equals the independent
    # re-implementation's, counter and obstacles
    layout = LayoutParams()
    starts, targets = _reference_layouts(3, 5, 150, layout)
    expected, history = batch_obstacles(np.random.default_rng(8), starts, targets, 2, layout)
    obstacles, counter = original_batch_obstacles(np.random.default_rng(8), starts, targets, 2, layout)
    assert counter.tolist() == history
    np.testing.assert_array_equal(obstacles, expected)
    assert history[-1] >= 34  # the batch stalled long enough to widen: the rule was exercised


@pytest.mark.parametrize("seed", [0, 1])
def test_batch_widening_matches_the_original_distribution(seed):
    # Kolmogorov-Smirnov on the obstacles' distance to the routes at 6 vehicles + 2 obstacles:
    # scenarios drawn one by one with the emulated counter against the original's batch rule
    layout = LayoutParams(widening_batch=200)
    starts, targets = _reference_layouts(seed, 6, 200, layout)
    original, _ = batch_obstacles(np.random.default_rng([seed, 1]), starts, targets, 2, layout)
    widening = batch_widening(6, 2, layout, True)
    ours = np.stack([sample_obstacles(np.random.default_rng([seed, i, 2]), starts[i], targets[i], 2, layout,
                                      "test", widening) for i in range(len(starts))])  # fmt: skip
    result = ks_2samp(_route_distances(starts, targets, original), _route_distances(starts, targets, ours))
    assert result.pvalue > 0.01


def test_obstacle_widening_and_the_reference_batch_size_act():
    layout = LayoutParams(widening_batch=1000)
    late = batch_widening(6, 2, layout, True)
    assert [late(r) for r in (1, 33, 34, 100)] == [0.0, 0.0, 0.0, 0.0]  # a large batch widens late
    small = batch_widening(6, 2, LayoutParams(widening_batch=50), True)
    rounds = range(1, 400)
    assert [small(r) for r in rounds] != [late(r) for r in rounds]
    # per-scenario widening (the old rule) widens from round 34 on, whatever the batch does
    per_scenario = LayoutParams(obstacle_widening="scenario", widening_batch=1000)
    found = 0
    for index in range(150):
        rng_a, rng_b = (np.random.default_rng([9, index]) for _ in range(2))
        a = sample_scenario(rng_a, 6, 2, layout, placement="test")
        b = sample_scenario(rng_b, 6, 2, per_scenario, placement="test")
        np.testing.assert_array_equal(a.starts, b.starts)
        found += not np.array_equal(a.obstacles, b.obstacles)
    assert found > 0


def _one_at_a_time_test_obstacles(rng, starts, targets, m, layout):
    """Section 4.5 as the original writes it: redraw each invalid (vehicle, slot) candidate on
    its own (across, along, radius), widening by the scenario's own round count."""
    direction = targets[:, :2] - starts[:, :2]
    length = np.linalg.norm(direction, axis=1)
    unit = direction / np.maximum(length, 1e-12)[:, None]
    left = np.stack([-unit[:, 1], unit[:, 0]], 1)
    lat, margin, radii = layout.obstacle_lateral, layout.obstacle_longitudinal_margin, layout.obstacle_radius

    def draw(v, widen):
        across = rng.uniform(0.0, lat + widen, 1)
        along = rng.uniform(-(margin + widen), length[[v]] + margin + widen)
        radius = rng.uniform(radii.low, radii.high, 1)
        return np.r_[starts[v, :2] + along * unit[v] + across * left[v], radius]

    def clear(disc):
        anchors = np.concatenate([starts[:, :2], targets[:, :2]])
        return np.linalg.norm(anchors - disc[:2], axis=1).min() - disc[2] - layout.obstacle_clearance > 0

    owner = np.repeat(np.arange(len(starts)), m)
    lat_draws = rng.uniform(0.0, lat, len(owner))
    along_draws = rng.uniform(-margin, length[owner] + margin)
    radius_draws = rng.uniform(radii.low, radii.high, len(owner))
    centre = starts[owner, :2] + along_draws[:, None] * unit[owner] + lat_draws[:, None] * left[owner]
    cand = np.column_stack([centre, radius_draws])
    rounds = 0
    while not all(clear(c) for c in cand):
        rounds += 1
        widen = float(np.floor(layout.widen_step * rounds / layout.widen_every))
        for i in [i for i, c in enumerate(cand) if not clear(c)]:
            cand[i] = draw(owner[i], widen)
    return cand[rng.choice(len(cand), m, replace=False)]


@pytest.mark.parametrize(("n", "m"), [(2, 3), (6, 2), (20, 5), (30, 10)])
def test_test_obstacles_redraw_at_once_exactly_as_one_at_a_time(n, m):
    from multinav.world.scenarios import sample_collision_vehicles, sample_obstacles

    grow = np.sqrt(max(n, 6) / 6)
    layout = LayoutParams(start_half_width=15 * grow, target_reach=20 * grow, scene_shift=0.0)
    for seed in range(3):
        starts, targets = sample_collision_vehicles(np.random.default_rng(seed), n, layout)
        ours = sample_obstacles(np.random.default_rng([seed, 1]), starts, targets, m, layout, "test")
        reference = _one_at_a_time_test_obstacles(np.random.default_rng([seed, 1]), starts, targets, m, layout)
        np.testing.assert_array_equal(ours, reference)  # bit for bit: the same stream, the same order


def test_the_root_seed_and_the_lateral_spread_of_the_targets_act():
    from multinav.data.scenario_sets import draw_split
    from multinav.params import Combination

    combos = [Combination(vehicles=3, obstacles=0, scenarios=4)]
    first = [s for _, _, s in draw_split("train", combos, 0, LayoutParams())]
    again = [s for _, _, s in draw_split("train", combos, 0, LayoutParams())]
    other = [s for _, _, s in draw_split("train", combos, 1, LayoutParams())]
    assert all(np.array_equal(a.starts, b.starts) for a, b in zip(first, again))
    assert not any(np.allclose(a.starts, b.starts) for a, b in zip(first, other))  # sample.seed
    for scenario in (s for _, _, s in draw_split("train", combos, 0, LayoutParams(target_lateral_sigma=0.0))):
        center = scenario.starts[:, :2].mean(0)
        toward = center - scenario.starts[:, :2]
        offset = scenario.targets[:, :2] - center
        # no spread: every target lies on its start's line through the starts' centre
        np.testing.assert_allclose(toward[:, 0] * offset[:, 1] - toward[:, 1] * offset[:, 0], 0.0, atol=1e-9)
    spread = [s for _, _, s in draw_split("train", combos, 0, LayoutParams(target_lateral_sigma=3.0))]
    center = spread[0].starts[:, :2].mean(0)
    toward, offset = center - spread[0].starts[:, :2], spread[0].targets[:, :2] - center
    assert np.abs(toward[:, 0] * offset[:, 1] - toward[:, 1] * offset[:, 0]).max() > 1.0
