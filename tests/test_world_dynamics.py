import math

import numpy as np
import pytest
import torch

from multinav.world.dynamics import BicycleModel, angle_error, wrap_angle

MODEL = BicycleModel.default()


def test_defaults_match_the_original():
    assert (MODEL.dt, MODEL.velocity_decay, MODEL.wheelbase) == (0.2, 0.99, 2.0)
    assert MODEL.top_speed == pytest.approx(20.0)


def test_straight_line_under_constant_pedal():
    beta, dt, a, v0, steps = 0.99, 0.2, 0.7, 1.5, 40
    state = np.array([3.0, -2.0, 0.0, v0])
    states = MODEL.rollout(state, np.tile([a, 0.0], (steps, 1)))
    k = np.arange(steps + 1)
    v = beta**k * v0 + a * dt * (1 - beta**k) / (1 - beta)
    x = 3.0 + dt * np.concatenate([[0.0], np.cumsum(v[:-1])])
    np.testing.assert_allclose(states[:, 3], v, rtol=1e-12)
    np.testing.assert_allclose(states[:, 0], x, rtol=1e-12)
    np.testing.assert_array_equal(states[:, 1:3], np.tile([-2.0, 0.0], (steps + 1, 1)))


def test_constant_curvature_arc_is_a_regular_polygon():
    # Pedal that exactly cancels the speed decay keeps v constant, so every Euler step has the
    # same length s = v dt and turns by the same angle d: the points lie on a circle of radius
    # s / (2 sin(d / 2)).
    v, steer, steps = 4.0, 0.3, 200
    a = (1 - MODEL.velocity_decay) * v / MODEL.dt
    states = MODEL.rollout(np.array([0.0, 0.0, 0.5, v]), np.tile([a, steer], (steps, 1)))
    np.testing.assert_allclose(states[:, 3], v, rtol=1e-12)
    s, d = v * MODEL.dt, v * MODEL.dt * math.tan(steer) / MODEL.wheelbase
    radius = s / (2 * math.sin(d / 2))
    # The circle's centre lies left of the first chord's midpoint.
    psi0 = 0.5
    mid = 0.5 * s * np.array([math.cos(psi0), math.sin(psi0)])
    centre = mid + radius * math.cos(d / 2) * np.array([-math.sin(psi0), math.cos(psi0)])
    np.testing.assert_allclose(np.linalg.norm(states[:, :2] - centre, axis=1), radius, rtol=1e-9)
    assert np.all(states[:, 2] >= -math.pi) and np.all(states[:, 2] < math.pi)
    np.testing.assert_allclose(np.diff(np.unwrap(states[:, 2])), d, rtol=1e-9)


def test_braking_to_rest():
    # Coasting: v_k = beta^k v0, and the distance converges to dt v0 / (1 - beta).
    v0 = 5.0
    states = MODEL.rollout(np.array([0.0, 0.0, 0.0, v0]), np.zeros((3000, 2)))
    assert states[-1, 0] == pytest.approx(MODEL.dt * v0 / (1 - MODEL.velocity_decay), rel=1e-9)
    # Full brake from a speed that one step can cancel stops the vehicle exactly.
    v = MODEL.dt / MODEL.velocity_decay
    nxt = MODEL.step(np.array([0.0, 0.0, 1.0, v]), np.array([-1.0, 0.5]))
    assert nxt[3] == pytest.approx(0.0, abs=1e-15)
    then = MODEL.step(nxt, np.array([0.0, 0.5]))
    np.testing.assert_allclose(then[:3], nxt[:3])


def test_no_speed_limit_allows_reversing():
    states = MODEL.rollout(np.zeros(4), np.tile([-1.0, 0.0], (10, 1)))
    assert states[-1, 3] < 0 and states[-1, 0] < 0


@pytest.mark.parametrize("shape", [(), (7,), (3, 5), (2, 3, 4)])
def test_numpy_and_torch_agree(shape):
    rng = np.random.default_rng(1)
    state = rng.normal(0, [10, 10, 3, 5], (*shape, 4))
    control = rng.uniform([-1, -0.8], [1, 0.8], (*shape, 2))
    ref = MODEL.step(state, control)
    got = MODEL.step(torch.from_numpy(state), torch.from_numpy(control)).numpy()
    assert ref.shape == (*shape, 4)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_rollout_batched_equals_stepwise_in_both_backends():
    rng = np.random.default_rng(2)
    state = rng.normal(0, 3, (6, 4))
    controls = rng.uniform([-1, -0.8], [1, 0.8], (6, 15, 2))
    states = MODEL.rollout(state, controls)
    s = state
    for k in range(15):
        s = MODEL.step(s, controls[:, k])
        np.testing.assert_array_equal(states[:, k + 1], s)
    t = MODEL.rollout(torch.from_numpy(state), torch.from_numpy(controls)).numpy()
    np.testing.assert_allclose(t, states, atol=1e-12)


def test_wrap_angle_range_and_angle_error():
    a = np.linspace(-20, 20, 10001)
    w = wrap_angle(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    assert wrap_angle(np.array(math.pi))[()] == pytest.approx(-math.pi)
    assert angle_error(np.array(3.1), np.array(-3.1)) == pytest.approx(2 * math.pi - 6.2)
    assert float(angle_error(torch.tensor(0.1), torch.tensor(-0.2))) == pytest.approx(0.3)


def test_clip_control_both_backends():
    u = np.array([[2.0, -1.0], [0.5, 0.1]])
    np.testing.assert_array_equal(MODEL.clip_control(u), [[1.0, -0.8], [0.5, 0.1]])
    np.testing.assert_array_equal(MODEL.clip_control(torch.from_numpy(u)).numpy(), MODEL.clip_control(u))


def test_the_world_block_sets_every_constant_of_the_model_and_the_footprint():
    from multinav.params import WorldParams
    from multinav.world.geometry import Footprint

    world = WorldParams(dt=0.1, velocity_decay=0.9, pedal_gain=2.0, wheelbase=3.0, pedal_max=0.5, steer_max=0.4,
                        vehicle_length=4.0, vehicle_width=2.0)  # fmt: skip
    model = BicycleModel.from_params(world)
    x, y, psi, v = model.step(np.array([1.0, 2.0, 0.0, 1.5]), np.array([0.5, 0.3]))
    assert (x, y) == pytest.approx((1.0 + 1.5 * 0.1, 2.0))
    assert psi == pytest.approx(1.5 * 0.1 * math.tan(0.3) / 3.0)
    assert v == pytest.approx(0.9 * 1.5 + 2.0 * 0.5 * 0.1)  # decay and pedal gain
    assert model.control_bounds.tolist() == [0.5, 0.4]
    assert Footprint.from_params(world).half_extents.tolist() == [2.0, 1.0]
