import math

import numpy as np
import pytest
from expert_problems import random_problem

import multinav.expert.solvers as solvers_module
from multinav.expert.cost import CostSpec, mpc_cost
from multinav.expert.rollout import ExpertPolicy
from multinav.expert.solvers import (
    FD_STEP,
    SOLVERS,
    Problem,
    control_box,
    forward_differences,
    make_solver,
    shift_and_hold,
    solver_from_params,
)
from multinav.expert.statuses import STATUSES
from multinav.params import CostWeights, ExpertParams, WorldParams

SPEC = CostSpec()
LOWER, UPPER = np.array([-1.0, -0.8]), np.array([1.0, 0.8])
NARROW_LOWER, NARROW_UPPER = np.array([-0.3, -0.25]), np.array([0.5, 0.4])


def problems(seed, n, m, horizon, count):
    rng = np.random.default_rng([seed, n, m, horizon])
    for _ in range(count):
        state, targets, obstacles, warm = random_problem(rng, n, m, horizon)
        yield Problem(state, targets, obstacles), warm


# ------------------------------------------------------------------------------ the box
@pytest.mark.parametrize("name", [s for s in SOLVERS if s != "policy"])  # a controller: test_label_teacher.py
@pytest.mark.parametrize("n, m", [(1, 0), (2, 2), (3, 1)])
def test_every_solver_stays_inside_the_box(name, n, m):
    solver = make_solver(name, SPEC, NARROW_LOWER, NARROW_UPPER)
    touched = 0
    for problem, warm in problems(1, n, m, 4, 3):
        solution = solver.solve(problem, warm * 2.0)  # a warm start partly outside the box
        assert solution.controls.shape == warm.shape
        assert np.all(solution.controls >= NARROW_LOWER) and np.all(solution.controls <= NARROW_UPPER)
        assert solution.status in STATUSES and solution.status != "error", solution.message
        assert solution.cost == pytest.approx(
            mpc_cost(SPEC, problem.state, problem.targets, problem.obstacles, solution.controls), rel=1e-12)
        touched += np.isclose(solution.controls, NARROW_LOWER, atol=1e-6).any() or np.isclose(
            solution.controls, NARROW_UPPER, atol=1e-6).any()
    assert touched  # the box binds: the test checks real bound handling, not an interior optimum


@pytest.mark.parametrize("name", ["slsqp", "ipopt"])
def test_solvers_improve_on_the_warm_start(name):
    solver = make_solver(name, SPEC, LOWER, UPPER)
    for problem, warm in problems(2, 2, 1, 6, 3):
        start = mpc_cost(SPEC, problem.state, problem.targets, problem.obstacles, warm)
        assert solver.solve(problem, warm).cost < start


# ------------------------------------------------------------- slsqp agrees with legacy
def smooth_cases():
    """One vehicle, no obstacles, target far away: distance is smooth and the heading weight off."""
    rng = np.random.default_rng(5)
    for _ in range(4):
        psi, v = rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 3.0)
        bearing = psi + rng.uniform(-0.2, 0.2)
        target = [40 * math.cos(bearing), 40 * math.sin(bearing), 0.0]
        warm = rng.uniform([-0.2, -0.2], [0.2, 0.2], (10, 1, 2))
        yield Problem(np.array([[0.0, 0.0, psi, v]]), np.array([target]), np.zeros((0, 3))), warm


@pytest.mark.parametrize("form", ["linear", "squared"])
def test_slsqp_and_legacy_agree_on_smooth_cases(form):
    spec = CostSpec(weights=CostWeights(heading=0.0), smoothness_form=form)
    fast = make_solver("slsqp", spec, LOWER, UPPER, tol=1e-5)
    legacy = make_solver("legacy", spec, LOWER, UPPER, tol=1e-5)
    interior = 0
    for problem, warm in smooth_cases():
        a, b = fast.solve(problem, warm), legacy.solve(problem, warm)
        assert a.status == b.status == "converged"
        np.testing.assert_allclose(a.control, b.control, atol=2e-3)
        assert a.cost == pytest.approx(b.cost, rel=1e-5)
        interior += abs(a.control[0, 1]) < 0.7  # steering off its bound: agreement is not just the box
    assert interior >= 2


# ------------------------------------------------- slsqp_fd is legacy, bit for bit
@pytest.mark.parametrize("n, m, horizon", [(1, 2, 8), (2, 1, 6), (3, 0, 4)])
def test_slsqp_fd_returns_the_legacy_plan_bit_for_bit(n, m, horizon):
    # the same SLSQP with the same finite differences: identical plans, statuses and iteration
    # counts, on problems where the margins bind and the solver runs into its kinks
    fast = make_solver("slsqp_fd", SPEC, LOWER, UPPER)
    legacy = make_solver("legacy", SPEC, LOWER, UPPER)
    moved = 0
    for problem, warm in problems(11, n, m, horizon, 3):
        a, b = fast.solve(problem, warm), legacy.solve(problem, warm)
        np.testing.assert_array_equal(a.controls, b.controls)
        assert (a.status, a.iterations, a.cost) == (b.status, b.iterations, b.cost)
        moved += not np.allclose(a.controls, np.clip(warm, LOWER, UPPER))
    assert moved == 3  # the solver did work: equality is not that of two untouched warm starts


def test_forward_differences_are_scipys_bit_for_bit_at_and_near_the_bounds():
    # the rule SLSQP applies when it is given no gradient: steps reversed where they would leave
    # the box, shrunk where neither direction fits, relative where the absolute step vanishes
    from scipy.optimize._numdiff import approx_derivative

    rng = np.random.default_rng(5)
    lower, upper = np.full(12, -1.0), np.full(12, 1.0)
    lower[10], upper[10] = 0.3, 0.3 + 1e-9  # neither direction fits a full step
    x0 = rng.uniform(-1, 1, 12)
    x0[:4] = [-1.0, 1.0, 1.0 - 1e-9, -1.0 + 1e-9]
    x0[10] = 0.3 + 4e-10

    def cost(x):
        return float(np.sum(np.sin(3 * x) * x**2) + np.prod(np.cos(x)))

    expected = approx_derivative(cost, x0, method="2-point", abs_step=FD_STEP, bounds=(lower, upper))
    ours = forward_differences(lambda points: np.array([cost(p) for p in points]), x0, lower, upper)
    assert ours.tolist() == expected.tolist()
    huge = np.array([3e8, -5e8])  # x + 1.5e-8 == x: SciPy's relative fallback step
    expected = approx_derivative(cost, huge, method="2-point", abs_step=FD_STEP, bounds=(-np.inf, np.inf))
    ours = forward_differences(lambda points: np.array([cost(p) for p in points]), huge,
                               np.full(2, -np.inf), np.full(2, np.inf))
    assert ours.tolist() == expected.tolist() and np.all(ours != 0)


def test_a_rounding_level_change_moves_the_original_algorithms_label():
    # Why "faithful" means bit for bit: from a warm start moved by 1e-12, SLSQP with
    # finite-difference gradients ends somewhere else, by far more than the perturbation.
    problem, warm = next(problems(4, 2, 0, 12, 1))
    solver = make_solver("slsqp_fd", SPEC, LOWER, UPPER)
    a = solver.solve(problem, warm)
    nudged = np.clip(warm + 1e-12 * np.random.default_rng(0).normal(size=warm.shape), LOWER, UPPER)
    b = solver.solve(problem, nudged)
    assert np.abs(a.controls - b.controls).max() > 1e-6


# -------------------------------------------------------------------------- bad input
def test_unknown_solver_name():
    with pytest.raises(ValueError, match="unknown expert solver 'sqp'.*slsqp_fd, slsqp, legacy, ipopt, best"):
        make_solver("sqp", SPEC, LOWER, UPPER)
    with pytest.raises(ValueError):
        ExpertParams(solver="sqp")


def test_inverted_bounds():
    with pytest.raises(ValueError, match="pedal bounds"):
        ExpertParams(control_lower=(1.0, -0.5), control_upper=(-1.0, 0.5))
    # control_box checks on its own, whatever built the params
    inverted = ExpertParams.model_construct(control_lower=(-1.0, 0.5), control_upper=(1.0, -0.5))
    with pytest.raises(ValueError, match="inverted or empty"):
        control_box(inverted, WorldParams())
    with pytest.raises(ValueError, match="inverted or empty"):
        control_box(ExpertParams.model_construct(control_lower=(0.2, 0.0), control_upper=(0.2, 0.5)),
                    WorldParams())
    with pytest.raises(ValueError, match="pi/2"):
        control_box(ExpertParams(control_lower=(-1.0, -1.6), control_upper=(1.0, 1.6)), WorldParams())


def test_default_box_is_the_world_limits():
    lower, upper = control_box(ExpertParams(), WorldParams())
    world = WorldParams()
    np.testing.assert_array_equal(upper, [world.pedal_max, world.steer_max])
    np.testing.assert_array_equal(lower, -upper)


def test_horizon_zero():
    with pytest.raises(ValueError):
        ExpertParams(horizon=0)
    solver = make_solver("slsqp", SPEC, LOWER, UPPER)
    with pytest.raises(ValueError, match="horizon must be at least 1"):
        ExpertPolicy(solver, 0)
    problem, _ = next(problems(3, 1, 0, 1, 1))
    with pytest.raises(ValueError, match="H >= 1"):
        solver.solve(problem, np.zeros((0, 1, 2)))


def test_solver_from_params_uses_the_configured_name_and_box():
    expert = ExpertParams(solver="legacy", control_lower=(-0.5, -0.3), control_upper=(0.5, 0.3))
    solver = solver_from_params(expert, WorldParams())
    assert solver.name == "legacy"
    np.testing.assert_array_equal(solver.upper, [0.5, 0.3])
    assert solver_from_params(expert, WorldParams(), "slsqp").name == "slsqp"


# ------------------------------------------------------------- a failed solve is data
def bad_warm(horizon, n):
    warm = np.full((horizon, n, 2), 3.0)
    warm[0, 0, 0] = np.nan
    warm[1, 0, 1] = -np.inf
    return warm


def expect_error_fallback(solution, problem, warm, lower, upper, text):
    assert solution.status == "error"
    assert text in solution.message
    expected = np.clip(np.nan_to_num(warm, nan=0.0, posinf=0.0, neginf=0.0), lower, upper)
    np.testing.assert_array_equal(solution.controls, expected)
    assert math.isfinite(solution.cost)
    assert solution.cost == mpc_cost(SPEC, problem.state, problem.targets, problem.obstacles, expected)


def test_exception_in_the_analytic_cost_becomes_an_error_status(monkeypatch):
    real = solvers_module.mpc_cost

    def broken(*args, grad=False, **keywords):
        if grad:  # what the optimiser calls; scoring the fallback plan still works
            raise FloatingPointError("boom in the gradient")
        return real(*args, **keywords)

    monkeypatch.setattr(solvers_module, "mpc_cost", broken)
    problem, _ = next(problems(4, 2, 1, 5, 1))
    warm = bad_warm(5, 2)
    solution = make_solver("slsqp", SPEC, LOWER, UPPER).solve(problem, warm)
    expect_error_fallback(solution, problem, warm, LOWER, UPPER, "FloatingPointError: boom in the gradient")


@pytest.mark.parametrize("name, cost", [("legacy", "mpc_cost_loop"), ("slsqp_fd", "loop_costs")])
def test_exception_in_a_finite_difference_cost_becomes_an_error_status(monkeypatch, name, cost):
    def broken(*args):
        raise RuntimeError(f"{name} cost failed")

    monkeypatch.setattr(solvers_module, cost, broken)
    problem, _ = next(problems(4, 1, 0, 5, 1))
    warm = bad_warm(5, 1)
    solution = make_solver(name, SPEC, LOWER, UPPER).solve(problem, warm)
    expect_error_fallback(solution, problem, warm, LOWER, UPPER, f"RuntimeError: {name} cost failed")


def test_exception_in_ipopt_becomes_an_error_status_and_best_falls_back_to_slsqp(monkeypatch):
    import multinav.expert.ipopt as ipopt_module

    def broken(*args, **kwargs):
        raise RuntimeError("nlp build failed")

    monkeypatch.setattr(ipopt_module, "_cached_build", broken)
    problem, warm = next(problems(6, 2, 0, 5, 1))
    solution = make_solver("ipopt", SPEC, LOWER, UPPER).solve(problem, bad_warm(5, 2))
    expect_error_fallback(solution, problem, bad_warm(5, 2), LOWER, UPPER, "nlp build failed")
    best = make_solver("best", SPEC, LOWER, UPPER).solve(problem, warm)
    slsqp = make_solver("slsqp", SPEC, LOWER, UPPER).solve(problem, warm)
    assert best.status != "error" and best.message.startswith("slsqp")
    np.testing.assert_array_equal(best.controls, slsqp.controls)


def test_non_finite_optimiser_output_becomes_an_error_status(monkeypatch):
    real = solvers_module.minimize

    def nan_result(*args, **kwargs):
        result = real(*args, **kwargs)
        result.x = np.full_like(result.x, np.nan)
        return result

    monkeypatch.setattr(solvers_module, "minimize", nan_result)
    problem, warm = next(problems(7, 1, 1, 4, 1))
    solution = make_solver("slsqp", SPEC, NARROW_LOWER, NARROW_UPPER).solve(problem, warm)
    expect_error_fallback(solution, problem, warm, NARROW_LOWER, NARROW_UPPER, "non-finite plan")


# ------------------------------------------------------------------------------- best
@pytest.mark.parametrize("n, m", [(1, 2), (2, 0), (2, 2), (3, 0)])
def test_best_is_never_worse_than_either_member(n, m):
    slsqp, ipopt = (make_solver(name, SPEC, LOWER, UPPER) for name in ("slsqp", "ipopt"))
    best = make_solver("best", SPEC, LOWER, UPPER)
    for problem, warm in problems(8, n, m, 6, 3):
        chosen = best.solve(problem, warm)
        assert chosen.solver == "best" and chosen.message.split(":")[0] in ("slsqp", "ipopt")
        assert chosen.cost <= slsqp.solve(problem, warm).cost
        assert chosen.cost <= ipopt.solve(problem, warm).cost


def test_shift_and_hold():
    plan = np.arange(4 * 2 * 2, dtype=float).reshape(4, 2, 2)
    shifted = shift_and_hold(plan)
    np.testing.assert_array_equal(shifted[:3], plan[1:])
    np.testing.assert_array_equal(shifted[3], plan[3])


# ------------------------------------------------------------ every solver option acts
def _solve(expert: ExpertParams):
    problem, warm = next(problems(11, 2, 1, 8, 1))
    return solver_from_params(expert, WorldParams()).solve(problem, warm)


@pytest.mark.parametrize("solver", ["slsqp_fd", "slsqp", "legacy"])
def test_slsqp_options_reach_every_slsqp_solver(solver):
    base = _solve(ExpertParams(solver=solver))
    short = _solve(ExpertParams(solver=solver, maxiter=2))
    assert short.iterations == 2 and base.iterations > 2 and short.status == "iteration_limit"
    loose = _solve(ExpertParams(solver=solver, tol=1.0))
    assert loose.iterations < base.iterations


def test_ipopt_options_reach_ipopt():
    base = _solve(ExpertParams(solver="ipopt"))
    short = _solve(ExpertParams(solver="ipopt", ipopt={"max_iter": 2}))
    assert short.iterations == 2 < base.iterations and short.status == "iteration_limit"
    loose = _solve(ExpertParams(solver="ipopt", ipopt={"tol": 1.0}))
    assert loose.iterations < base.iterations
    barrier = _solve(ExpertParams(solver="ipopt", ipopt={"mu_init": 10.0}))
    assert not np.array_equal(barrier.controls, base.controls)


def test_the_label_fingerprint_holds_only_the_chosen_solvers_options(tmp_path):
    from default_params import default_params_raw

    from multinav.expert.labeling import label_settings
    from multinav.params import parse_params

    raw = default_params_raw(tmp_path)

    def settings(**expert):
        return label_settings(parse_params({**raw, "expert": {**raw["expert"], **expert}}))["expert"]

    assert settings(solver="slsqp_fd") == settings(solver="slsqp_fd", ipopt={"max_iter": 3})
    assert settings(solver="slsqp_fd") != settings(solver="slsqp_fd", maxiter=3)
    assert settings(solver="ipopt") == settings(solver="ipopt", maxiter=3)
    assert settings(solver="ipopt") != settings(solver="ipopt", ipopt={"max_iter": 3})
    assert settings(solver="best") != settings(solver="best", ipopt={"max_iter": 3})
    assert settings(solver="best") != settings(solver="best", maxiter=3)
