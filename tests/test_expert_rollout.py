import math

import numpy as np
import pytest

from multinav.expert.cost import CostSpec
from multinav.expert.noise import StateNoise, noise_scale
from multinav.expert.rollout import ExpertPolicy, has_stopped, reached_goal, rollout_expert, trajectory_rng
from multinav.expert.solvers import SlsqpSolver, Solution, make_solver, shift_and_hold
from multinav.params import LabelParams, LayoutParams, NoiseParams
from multinav.world.dynamics import angle_error
from multinav.world.scenarios import Scenario, sample_scenario

SPEC = CostSpec()
LOWER, UPPER = np.array([-1.0, -0.8]), np.array([1.0, 0.8])
QUIET = LabelParams(steps=12, noise=NoiseParams(enabled=False))


class Recording:
    """A solver wrapper that keeps every (state, warm start, previous) it was asked to solve."""

    def __init__(self, inner):
        self.inner, self.spec, self.lower, self.upper = inner, inner.spec, inner.lower, inner.upper
        self.name, self.calls = inner.name, []

    def solve(self, problem, warm, previous=None):
        self.calls.append((problem.state.copy(), warm.copy(), previous))
        return self.inner.solve(problem, warm, previous)


def scenario(n=2, m=1, seed=3) -> Scenario:
    return sample_scenario(np.random.default_rng(seed), n, m, LayoutParams())


def assert_states_follow_the_model(traj, model=SPEC.model):
    nxt = [model.step(s, u[0]) for s, u in zip(traj.states, traj.controls)]
    after = np.concatenate([traj.states[1:], traj.final_state[None]])
    np.testing.assert_allclose(after[..., [0, 1, 3]], np.stack(nxt)[..., [0, 1, 3]], rtol=1e-12, atol=1e-12)
    assert np.all(angle_error(after[..., 2], np.stack(nxt)[..., 2]) < 1e-12)


# ---------------------------------------------------------------------- noise-free rollouts
def test_noise_free_rollout_is_deterministic_and_follows_the_model():
    scene = scenario()
    solver = Recording(make_solver("slsqp", SPEC, LOWER, UPPER))
    a = rollout_expert(scene, solver, 5, QUIET, np.random.default_rng(0), "s0")
    b = rollout_expert(scene, make_solver("slsqp", SPEC, LOWER, UPPER), 5, QUIET, np.random.default_rng(99))
    assert a.n_samples == QUIET.steps and not a.stopped_early
    assert a.states.shape == (12, 2, 4) and a.controls.shape == (12, 5, 2, 2)
    for key in ("states", "controls", "cost", "iterations", "final_state"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert a.status == b.status
    np.testing.assert_array_equal(a.states[0], scene.starts)
    np.testing.assert_array_equal(a.targets, scene.targets)
    np.testing.assert_array_equal(a.obstacles, scene.obstacles)
    assert_states_follow_the_model(a)
    # warm starts: zeros first, then the previous plan shifted with its last step held
    warms = [w for _, w, _ in solver.calls]
    np.testing.assert_array_equal(warms[0], np.zeros((5, 2, 2)))
    for t in range(1, a.n_samples):
        np.testing.assert_array_equal(warms[t], shift_and_hold(a.controls[t - 1]))
        np.testing.assert_array_equal(solver.calls[t][2].controls, a.controls[t - 1])  # duals come along
    for t in range(a.n_samples):
        np.testing.assert_array_equal(solver.calls[t][0], a.states[t])


def test_noisy_rollout_depends_only_on_its_generator():
    label = LabelParams(steps=14)
    scene = scenario(1, 0, seed=5)
    runs = [rollout_expert(scene, make_solver("slsqp", SPEC, LOWER, UPPER), 4, label, trajectory_rng(1, s))
            for s in (7, 7, 8)]
    np.testing.assert_array_equal(runs[0].states, runs[1].states)
    assert not np.allclose(runs[0].states[-1], runs[2].states[-1])
    # from step 10 on the noise is large: the states leave the noise-free model path
    nxt = SPEC.model.step(runs[0].states[11], runs[0].controls[11][0])
    assert np.abs(runs[0].states[12] - nxt).max() > 1e-3


def test_stop_rule_ends_a_rollout_at_rest_on_its_target():
    # a vehicle parked on its target: zero plan is optimal, nothing moves, and the rollout stops
    # as soon as the history holds stop_window + 1 states
    scene = Scenario(np.array([[1.0, 2.0, 0.3, 0.0]]), np.array([[1.0, 2.0, 0.3]]), np.zeros((0, 3)))
    label = LabelParams(steps=50, noise=NoiseParams(enabled=False))
    traj = rollout_expert(scene, make_solver("slsqp", SPEC, LOWER, UPPER), 4, label, np.random.default_rng(0))
    assert traj.stopped_early and traj.n_samples == label.stop_window
    assert traj.success


def test_a_failed_solve_is_recorded_and_the_rollout_goes_on():
    class FailsAtStep(SlsqpSolver):
        def __init__(self, fail_at):
            super().__init__(SPEC, LOWER, UPPER)
            self.fail_at, self.count = fail_at, 0

        def _solve(self, problem, warm, previous, started):
            self.count += 1
            if self.count - 1 == self.fail_at:
                raise ArithmeticError("solver blew up")
            return super()._solve(problem, warm, previous, started)

    traj = rollout_expert(scenario(), FailsAtStep(3), 5, QUIET, np.random.default_rng(0))
    assert traj.n_samples == QUIET.steps
    assert traj.status[3] == "error" and traj.status.count("error") == 1
    assert any(m.startswith("step 3:") and "solver blew up" in m for m in traj.messages)
    np.testing.assert_array_equal(traj.controls[3], np.clip(shift_and_hold(traj.controls[2]), LOWER, UPPER))
    assert_states_follow_the_model(traj)


def test_horizon_zero_fails_before_any_solve():
    solver = Recording(make_solver("slsqp", SPEC, LOWER, UPPER))
    with pytest.raises(ValueError, match="horizon must be at least 1"):
        rollout_expert(scenario(), solver, 0, QUIET, np.random.default_rng(0))
    assert solver.calls == []


# ------------------------------------------------------------------------------ stop rule
def still_history(length, n=2):
    return [np.array([[0.0, 0.0, 0.5, 0.0], [3.0, 1.0, -2.0, 0.0]][:n]) for _ in range(length)]


def creeping(per_step_move, per_step_turn, length=11, start_psi=0.0):
    """One vehicle moving ``per_step_move`` along x and turning ``per_step_turn`` per step."""
    return [np.array([[k * per_step_move, 0.0, start_psi + k * per_step_turn, 0.0]]) for k in range(length)]


def test_stop_rule_needs_more_than_window_states():
    label = LabelParams()
    assert not has_stopped(still_history(label.stop_window), label)
    assert has_stopped(still_history(label.stop_window + 1), label)


def test_stop_rule_sums_the_last_window_minus_one_steps():
    # window 10: the last 10 states hold 9 steps; 9 * 0.005 = 0.045 < 0.05 but 9 * 0.006 = 0.054
    label = LabelParams(stop_window=10, stop_tolerance=0.05)
    assert has_stopped(creeping(0.005, 0.0), label)
    assert not has_stopped(creeping(0.006, 0.0), label)
    # turning: 9 * 0.011 = 0.099 < 0.1, 9 * 0.012 = 0.108
    assert has_stopped(creeping(0.0, 0.011), label)
    assert not has_stopped(creeping(0.0, -0.012), label)


def test_stop_rule_wraps_heading_differences():
    label = LabelParams(stop_window=10, stop_tolerance=0.05)
    history = creeping(0.0, 0.004, start_psi=math.pi - 0.02)
    for s in history:
        s[:, 2] = (s[:, 2] + math.pi) % (2 * math.pi) - math.pi  # crosses +pi -> -pi
    assert history[0][0, 2] > 3.0 and history[-1][0, 2] < -3.0
    assert has_stopped(history, label)


def test_stop_rule_ignores_motion_before_the_window_and_needs_every_vehicle():
    label = LabelParams(stop_window=10, stop_tolerance=0.05)
    moving = [np.array([[float(k), 0.0, 0.0, 1.0]]) for k in range(30)]
    assert has_stopped(moving + [moving[-1]] * 9, label)  # the window is ten copies of the last state
    assert not has_stopped(moving + [moving[-1]] * 8, label)  # ... or still holds the last 1 m step
    two = [np.concatenate([still_history(1, 1)[0], c]) for c in creeping(0.01, 0.0)]
    assert not has_stopped(two, label)  # one vehicle still, the other creeping 0.09 m


def test_reached_goal_needs_every_vehicle_within_both_tolerances():
    label = LabelParams(position_tolerance=1.0, angle_tolerance=0.2)
    targets = np.array([[0.0, 0.0, math.pi - 0.05], [10.0, 0.0, 0.0]])
    ok = np.array([[0.6, 0.7, -math.pi + 0.05, 3.0], [10.0, 0.9, 0.19, 0.0]])
    assert reached_goal(ok, targets, label)
    far = ok.copy()
    far[1, 1] = 1.01
    assert not reached_goal(far, targets, label)
    turned = ok.copy()
    turned[0, 2] = math.pi - 0.26
    assert not reached_goal(turned, targets, label)


# ---------------------------------------------------------------------------------- noise
@pytest.mark.parametrize("t, base, expected", [
    (1, 1.0, 0.0), (9, 1.0, 0.0), (9, 1.001, 0.001), (10, 1.0, 1 - 10 / 120), (10, 1.001, 1.001 - 10 / 120),
    (60, 1.0, 0.5), (60, 1.001, 0.501), (120, 1.0, 0.0), (120, 1.001, 0.001),
])
def test_noise_scale_schedule(t, base, expected):
    assert noise_scale(t, 120, base, 10) == pytest.approx(expected, abs=1e-15)


def test_noise_has_the_scheduled_spread_and_a_per_trajectory_base():
    params = NoiseParams()
    noise = StateNoise(params, 120, np.random.default_rng(0))
    assert noise.base in params.base_offsets
    draws = noise(60, np.zeros((20000, 4)))
    expected = np.asarray(params.sigma) * (noise.base - 0.5)
    np.testing.assert_allclose(draws.std(0), expected, rtol=0.03)
    np.testing.assert_allclose(draws.mean(0), 0.0, atol=4 * expected.max() / math.sqrt(20000))
    bases = {StateNoise(params, 120, np.random.default_rng(s)).base for s in range(40)}
    assert bases == set(params.base_offsets)
    state = np.ones((3, 4))
    assert StateNoise(NoiseParams(enabled=False), 120, np.random.default_rng(0))(60, state) is state


# ---------------------------------------------------------------------- trajectory seeding
def test_trajectory_rng_depends_only_on_the_two_seeds():
    first = trajectory_rng(4, 123).normal(size=6)
    np.random.default_rng(0).normal(size=100)  # unrelated global activity changes nothing
    trajectory_rng(4, 999).normal(size=50)
    np.testing.assert_array_equal(trajectory_rng(4, np.int64(123)).normal(size=6), first)
    assert not np.array_equal(trajectory_rng(5, 123).normal(size=6), first)
    assert not np.array_equal(trajectory_rng(4, 124).normal(size=6), first)
    assert not np.array_equal(trajectory_rng(123, 4).normal(size=6), first)


# ---------------------------------------------------------------------- the expert policy
def test_expert_policy_warm_starts_from_the_shifted_previous_plan():
    solver = Recording(make_solver("slsqp", SPEC, LOWER, UPPER))
    policy = ExpertPolicy(solver, 6)
    scene = scenario(2, 1)
    first = policy.act(scene.starts, scene.targets, scene.obstacles)
    assert isinstance(first, Solution) and first.controls.shape == (6, 2, 2)
    np.testing.assert_array_equal(solver.calls[0][1], np.zeros((6, 2, 2)))
    assert solver.calls[0][2] is None
    states = SPEC.model.step(scene.starts, first.control)
    second = policy.act(states, scene.targets, scene.obstacles, first)
    np.testing.assert_array_equal(solver.calls[1][1], shift_and_hold(first.controls))
    assert solver.calls[1][2] is first
    # a bare plan is shifted too; a plan of the wrong shape falls back to zeros
    policy.act(states, scene.targets, scene.obstacles, second.controls)
    np.testing.assert_array_equal(solver.calls[2][1], shift_and_hold(second.controls))
    assert solver.calls[2][2] is None
    policy.act(states, scene.targets, scene.obstacles, np.ones((4, 2, 2)))
    np.testing.assert_array_equal(solver.calls[3][1], np.zeros((6, 2, 2)))


def test_expert_policy_in_closed_loop_matches_the_noise_free_rollout():
    scene = scenario(2, 0, seed=11)
    traj = rollout_expert(scene, make_solver("slsqp", SPEC, LOWER, UPPER), 5, QUIET, np.random.default_rng(0))
    policy = ExpertPolicy(make_solver("slsqp", SPEC, LOWER, UPPER), 5)
    states, solution = scene.starts.astype(float), None
    for t in range(traj.n_samples):
        np.testing.assert_allclose(states, traj.states[t], rtol=1e-12, atol=1e-12)
        solution = policy.act(states, scene.targets, scene.obstacles, solution)
        states = SPEC.model.step(states, solution.control)
