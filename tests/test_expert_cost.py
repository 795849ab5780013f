import math

import numpy as np
import pytest
from expert_problems import random_problem

from multinav.expert.compiled import loop_costs
from multinav.expert.cost import (
    OBSTACLE_EPS,
    CostSpec,
    check_problem,
    mpc_cost,
    mpc_cost_loop,
    predicted_states,
)
from multinav.params import CostWeights
from multinav.world.dynamics import BicycleModel, angle_error

MODEL = BicycleModel.default()
FORMS = [(s, p) for s in ("linear", "squared") for p in ("ordered", "unordered")]


def spec_of(form="linear", pairs="ordered", **weights) -> CostSpec:
    return CostSpec(MODEL, CostWeights(**weights), form, pairs)


def stepped_states(state, controls):
    """s_1..s_H (H, N, 4) by stepping the model H times."""
    out, current = [], state
    for k in range(controls.shape[0]):
        current = MODEL.step(current, controls[k])
        out.append(current)
    return np.stack(out)


# ------------------------------------------------------------------ vectorised == plain loop
@pytest.mark.parametrize("smoothness, pairs", FORMS)
@pytest.mark.parametrize("n, m, horizon", [(1, 0, 1), (1, 0, 20), (1, 3, 7), (2, 0, 20), (2, 2, 13),
                                           (3, 0, 20), (3, 4, 5), (4, 1, 20)])
def test_vectorised_cost_equals_plain_loop(n, m, horizon, smoothness, pairs):
    spec = spec_of(smoothness, pairs)
    rng = np.random.default_rng([n, m, horizon, len(smoothness), len(pairs)])
    for _ in range(5):
        state, targets, obstacles, controls = random_problem(rng, n, m, horizon)
        expected = mpc_cost_loop(spec, state, targets, obstacles, controls)
        value, _ = mpc_cost(spec, state, targets, obstacles, controls, grad=True)
        assert mpc_cost(spec, state, targets, obstacles, controls) == value
        assert value == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("smoothness, pairs", FORMS)
@pytest.mark.parametrize("n, m, horizon", [(1, 0, 20), (1, 3, 20), (2, 2, 13), (3, 0, 20), (5, 2, 9)])
def test_compiled_batch_equals_the_plain_loop_bit_for_bit(n, m, horizon, smoothness, pairs):
    # what a finite-difference gradient divides: cost differences of plans 1e-8 apart, so the
    # compiled values must be the loop's exactly, not approximately (the kernel calls the C
    # library's cos and sin; the steering's tangent it takes from numpy, whose tan differs)
    spec = spec_of(smoothness, pairs)
    rng = np.random.default_rng([n, m, horizon, 7])
    for _ in range(3):
        state, targets, obstacles, controls = random_problem(rng, n, m, horizon)
        plans = controls + 1e-8 * rng.normal(size=(2 * n * horizon + 1, *controls.shape))
        batch = loop_costs(spec, state, targets, obstacles, plans)
        loop = [mpc_cost_loop(spec, state, targets, obstacles, plan) for plan in plans]
        assert batch.tolist() == loop
        assert len(set(loop)) > 1  # the perturbations change the cost: the test can see order


def test_random_problems_exercise_every_term():
    # the equality test above is only meaningful if obstacle and vehicle terms are active
    spec = spec_of()
    rng = np.random.default_rng(0)
    hits = {"obstacle": 0, "vehicle": 0}
    for _ in range(20):
        state, targets, obstacles, controls = random_problem(rng, 3, 3, 20)
        base = mpc_cost_loop(spec, state, targets, obstacles, controls)
        hits["obstacle"] += base != mpc_cost_loop(spec_of(obstacle=0.0), state, targets, obstacles, controls)
        hits["vehicle"] += base != mpc_cost_loop(spec_of(vehicle=0.0), state, targets, obstacles, controls)
    assert hits["obstacle"] >= 10 and hits["vehicle"] >= 10


@pytest.mark.parametrize("seed", range(5))
def test_ordered_pairs_double_the_vehicle_weight(seed):
    state, targets, obstacles, controls = random_problem(np.random.default_rng(seed), 3, 2, 10)
    ordered = mpc_cost(spec_of("squared", "ordered"), state, targets, obstacles, controls)
    unordered_double = mpc_cost(spec_of("squared", "unordered", vehicle=400.0), state, targets, obstacles, controls)
    assert ordered == pytest.approx(unordered_double, rel=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_linear_smoothness_telescopes(seed):
    state, targets, obstacles, controls = random_problem(np.random.default_rng(seed), 2, 1, 12)
    without = mpc_cost(spec_of(smoothness=0.0), state, targets, obstacles, controls)
    linear = mpc_cost(spec_of("linear", smoothness=0.3), state, targets, obstacles, controls)
    squared = mpc_cost(spec_of("squared", smoothness=0.3), state, targets, obstacles, controls)
    assert linear - without == pytest.approx(0.3 * (controls[-1] - controls[0]).sum(), abs=1e-9)
    assert squared - without == pytest.approx(0.3 * (np.diff(controls, axis=0) ** 2).sum(), abs=1e-9)


# ---------------------------------------------------------------------------- closed forms
def test_vehicle_at_rest_on_target_with_zero_plan_costs_nothing():
    state = np.array([[2.0, -1.0, 0.4, 0.0]])
    targets = np.array([[2.0, -1.0, 0.4]])
    for smoothness, pairs in FORMS:
        spec = spec_of(smoothness, pairs)
        assert mpc_cost(spec, state, targets, np.zeros((0, 3)), np.zeros((20, 1, 2))) == 0.0
        assert mpc_cost_loop(spec, state, targets, np.zeros((0, 3)), np.zeros((20, 1, 2))) == 0.0


def test_vehicle_at_rest_off_target_with_one_obstacle_and_a_steering_plan():
    # At rest with zero pedal the vehicle never moves, whatever the steering: every step pays the
    # same distance, heading and obstacle terms; the smoothness term sees only the steering.
    horizon = 8
    state = np.array([[0.0, 0.0, 0.0, 0.0]])
    targets = np.array([[3.0, 4.0, math.pi / 2]])
    obstacles = np.array([[0.0, 2.0, 0.5]])  # edge 1.5 m away, inside the 3 m margin
    steer = np.linspace(-0.6, 0.5, horizon)
    controls = np.zeros((horizon, 1, 2))
    controls[:, 0, 1] = steer
    d = 1.5 + OBSTACLE_EPS
    per_step = 1.0 * 5.0 + 0.5 * math.pi / 2 + 200.0 * (1 / d - 1 / 3.0)
    linear = mpc_cost(spec_of("linear"), state, targets, obstacles, controls)
    assert linear == pytest.approx(horizon * per_step + 0.1 * (0.5 - -0.6), rel=1e-12)
    squared = mpc_cost(spec_of("squared"), state, targets, obstacles, controls)
    assert squared == pytest.approx(horizon * per_step + 0.1 * (horizon - 1) * (1.1 / (horizon - 1)) ** 2, rel=1e-12)


def test_obstacle_beyond_margin_and_inside_obstacle():
    state = np.array([[0.0, 0.0, 0.0, 0.0]])
    targets = np.array([[0.0, 0.0, 0.0]])
    zero = np.zeros((4, 1, 2))
    far = np.array([[0.0, 3.6, 0.5]])  # edge 3.1 m away: outside the margin
    assert mpc_cost(spec_of(), state, targets, far, zero) == 0.0
    inside = np.array([[0.2, 0.0, 0.5]])  # centre inside the obstacle: distance clipped to eps
    assert mpc_cost(spec_of(), state, targets, inside, zero) == pytest.approx(
        4 * 200.0 * (1 / OBSTACLE_EPS - 1 / 3.0), rel=1e-12)


@pytest.mark.parametrize("pairs, factor", [("ordered", 2.0), ("unordered", 1.0)])
def test_two_vehicles_at_rest_inside_the_vehicle_margin(pairs, factor):
    state = np.array([[0.0, 0.0, 0.0, 0.0], [4.0, 0.0, math.pi, 0.0]])
    targets = state[:, :3].copy()
    value = mpc_cost(spec_of(pairs=pairs), state, targets, np.zeros((0, 3)), np.zeros((6, 2, 2)))
    assert value == pytest.approx(6 * factor * 200.0 * (1 / 4.0 - 1 / 5.0), rel=1e-12)


def test_coasting_straight_toward_a_far_target():
    # v_k = beta^k v0 and x_k = dt v0 (1 - beta^k) / (1 - beta): J = sum_k (X - x_k).
    horizon, v0, far = 20, 3.0, 100.0
    state = np.array([[0.0, 0.0, 0.0, v0]])
    targets = np.array([[far, 0.0, 0.0]])
    k = np.arange(1, horizon + 1)
    x = MODEL.dt * v0 * (1 - MODEL.velocity_decay**k) / (1 - MODEL.velocity_decay)
    value = mpc_cost(spec_of(), state, targets, np.zeros((0, 3)), np.zeros((horizon, 1, 2)))
    assert value == pytest.approx((far - x).sum(), rel=1e-12)


# ------------------------------------------------------------------------ analytic gradient
def kink_clearance(spec, state, targets, obstacles, controls) -> float:
    """How far (in metres or radians) the predicted states are from any kink of J."""
    w = spec.weights
    s = predicted_states(spec.model, state, controls)
    px, py = s[..., 0], s[..., 1]
    err = angle_error(s[..., 2], targets[:, 2])
    gaps = [np.hypot(px - targets[:, 0], py - targets[:, 1]).ravel(), err.ravel(), (math.pi - err).ravel()]
    if obstacles.shape[0]:
        outside = np.hypot(px[..., None] - obstacles[:, 0], py[..., None] - obstacles[:, 1]) - obstacles[:, 2]
        gaps += [outside.ravel() * 10, np.abs(outside - w.obstacle_margin).ravel()]
    n = state.shape[0]
    if n > 1:
        i, j = np.triu_indices(n, 1)
        dd = np.hypot(px[:, i] - px[:, j], py[:, i] - py[:, j])
        gaps += [dd.ravel() * 10, np.abs(dd - w.vehicle_margin).ravel()]
    return float(min(g.min() for g in gaps))


def smooth_problems(rng, n, m, horizon, spec, count):
    """Random problems at least 1e-2 from every kink (and 0.1 m clear of every obstacle edge)."""
    found = []
    while len(found) < count:
        problem = random_problem(rng, n, m, horizon)
        if kink_clearance(spec, *problem) > 1e-2:
            found.append(problem)
    return found


def central_difference(f, controls, h=1e-6):
    grad = np.zeros_like(controls)
    for idx in np.ndindex(controls.shape):
        up, down = controls.copy(), controls.copy()
        up[idx] += h
        down[idx] -= h
        grad[idx] = (f(up) - f(down)) / (2 * h)
    return grad


@pytest.mark.parametrize("smoothness, pairs", FORMS)
@pytest.mark.parametrize("n, m, horizon", [(1, 0, 20), (1, 2, 10), (2, 0, 15), (2, 2, 10), (3, 1, 8)])
def test_gradient_matches_central_differences(n, m, horizon, smoothness, pairs):
    spec = spec_of(smoothness, pairs)
    rng = np.random.default_rng([n, m, horizon, 7])
    for state, targets, obstacles, controls in smooth_problems(rng, n, m, horizon, spec, 2):
        _, grad = mpc_cost(spec, state, targets, obstacles, controls, grad=True)

        def cost(u, state=state, targets=targets, obstacles=obstacles):
            return mpc_cost_loop(spec, state, targets, obstacles, u)

        numeric = central_difference(cost, controls)
        np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(numeric).max()))


def test_gradient_terms_are_all_checked():
    # the gradient test is meaningful only if its problems have active margin terms
    spec = spec_of()
    rng = np.random.default_rng([3, 1, 8, 7])
    active = 0
    for state, targets, obstacles, controls in smooth_problems(rng, 3, 1, 8, spec, 4):
        _, with_margins = mpc_cost(spec, state, targets, obstacles, controls, grad=True)
        _, without = mpc_cost(spec_of(obstacle=0.0, vehicle=0.0), state, targets, obstacles, controls, grad=True)
        active += not np.allclose(with_margins, without)
    assert active >= 2


# ------------------------------------------------------------------------ predicted states
@pytest.mark.parametrize("n, horizon", [(1, 1), (1, 20), (3, 20), (5, 9)])
def test_predicted_states_equal_stepping_the_model(n, horizon):
    rng = np.random.default_rng([n, horizon])
    state, _, _, controls = random_problem(rng, n, 0, horizon)
    expected = stepped_states(state, controls)
    wrapped = predicted_states(MODEL, state, controls)
    np.testing.assert_allclose(wrapped[..., [0, 1, 3]], expected[..., [0, 1, 3]], rtol=1e-12, atol=1e-12)
    assert np.all(angle_error(wrapped[..., 2], expected[..., 2]) < 1e-12)
    assert np.all((wrapped[..., 2] >= -math.pi) & (wrapped[..., 2] < math.pi))
    unwrapped = predicted_states(MODEL, state, controls, wrap=False)
    assert np.all(angle_error(unwrapped[..., 2], expected[..., 2]) < 1e-12)
    turn = np.diff(np.concatenate([state[None, :, 2], unwrapped[..., 2]]), axis=0)
    speed = np.concatenate([state[None, :, 3], expected[:-1, :, 3]])
    np.testing.assert_allclose(turn, speed * MODEL.dt * np.tan(controls[..., 1]) / MODEL.wheelbase, atol=1e-12)


@pytest.mark.parametrize("shapes", [
    ((2, 3), (2, 3), (0, 3), (5, 2, 2)),
    ((2, 4), (1, 3), (0, 3), (5, 2, 2)),
    ((2, 4), (2, 3), (1, 2), (5, 2, 2)),
    ((2, 4), (2, 3), (0, 3), (0, 2, 2)),
    ((2, 4), (2, 3), (0, 3), (5, 3, 2)),
])
def test_check_problem_rejects_bad_shapes(shapes):
    with pytest.raises(ValueError, match="must be"):
        check_problem(*(np.zeros(s) for s in shapes))
