"""The local expert (``expert.scope: local``): each vehicle's block of the scene's problem."""

import numpy as np
import pytest
from expert_problems import random_problem

from multinav.expert.cost import CostSpec, mpc_cost, mpc_cost_loop, predicted_states
from multinav.expert.local import LocalSolver
from multinav.expert.rollout import rollout_expert, trajectory_rng
from multinav.expert.solvers import Problem, make_solver, solver_from_params
from multinav.params import ExpertParams, WorldParams
from multinav.world.scenarios import Scenario

LOWER, UPPER = np.array([-1.0, -0.8]), np.array([1.0, 0.8])


def _local(**options) -> LocalSolver:
    """The local expert around ``slsqp`` on the default cost and the world's box."""
    return LocalSolver(make_solver("slsqp", CostSpec(), LOWER, UPPER), **options)


def _block_cost(spec, state, targets, obstacles, plan, members, own):
    """J of the plans ``own`` (H, len(members), 2) of vehicles ``members`` against the other
    vehicles of ``plan`` held."""
    members = np.atleast_1d(members)
    others = np.setdiff1d(np.arange(state.shape[0]), members)
    paths = predicted_states(spec.model, state, plan)[:, others, :2]
    return mpc_cost(spec, state[members], targets[members], obstacles, own, neighbours=paths)


@pytest.mark.parametrize("counting", ["ordered", "unordered"])
@pytest.mark.parametrize("members", [[0], [1], [2], [3], [0, 2], [1, 2, 3]])
def test_a_blocks_cost_differs_from_the_scenes_cost_by_a_constant(counting, members):
    # The scene's J by the plain loop (an independent implementation): changing the plans of the
    # block's vehicles changes it exactly as much as it changes the block's cost (the pairs inside
    # the block and those with the held vehicles, each with its weight in the scene).
    spec = CostSpec(pair_counting=counting)
    rng = np.random.default_rng(3)
    state, targets, obstacles, plan = random_problem(rng, 4, 2, 8)
    state[:, :2] *= 0.4  # crowd them: the pair terms are active
    changed = plan.copy()
    changed[:, members] = rng.uniform(LOWER, UPPER, (8, len(members), 2))
    scene = mpc_cost_loop(spec, state, targets, obstacles, changed) - mpc_cost_loop(
        spec, state, targets, obstacles, plan)
    block = _block_cost(spec, state, targets, obstacles, plan, members, changed[:, members]) - (
        _block_cost(spec, state, targets, obstacles, plan, members, plan[:, members]))
    assert abs(scene) > 1.0
    assert block == pytest.approx(scene, rel=1e-9, abs=1e-9)


def test_engaged_groups_join_pairs_through_shared_vehicles_up_to_the_group_size():
    # Five vehicles standing still: 0-1 within the 5 m margin; 2-3 and 3-4 too (a chain), 2-4 not.
    paths = np.broadcast_to(np.array([[0.0, 0.0], [4.0, 0.0], [40.0, 0.0], [44.0, 0.0], [48.0, 0.0]]), (6, 5, 2))
    as_lists = lambda groups: [g.tolist() for g in groups]  # noqa: E731
    assert as_lists(_local(group=3).engaged_groups(paths)) == [[0, 1], [2, 3, 4]]
    assert as_lists(_local(group=2).engaged_groups(paths)) == [[0, 1]]  # the chain of three is left alone
    moved = paths.copy()
    moved[-1, 1] = [20.0, 0.0]  # 1 meets 0 only now and then: any step within the margin engages
    assert as_lists(_local(group=3).engaged_groups(moved)) == [[0, 1], [2, 3, 4]]
    apart = paths.copy()
    apart[:, 1] = [6.0, 0.0]  # outside the margin at every step: 0 and 1 are not engaged
    assert as_lists(_local(group=3).engaged_groups(apart)) == [[2, 3, 4]]


def test_the_gradient_with_neighbours_matches_central_differences():
    spec = CostSpec()
    rng = np.random.default_rng(5)
    state, targets, obstacles, plan = random_problem(rng, 3, 1, 6)
    state[:, :2] *= 0.4
    paths = predicted_states(spec.model, state, plan)[:, 1:, :2]
    own = plan[:, :1].copy()
    value, grad = mpc_cost(spec, state[:1], targets[:1], obstacles, own, grad=True, neighbours=paths)
    assert value > mpc_cost(spec, state[:1], targets[:1], obstacles, own)  # the pair terms act
    step = 1e-6
    for index in np.ndindex(own.shape):
        up, down = own.copy(), own.copy()
        up[index] += step
        down[index] -= step
        numeric = (mpc_cost(spec, state[:1], targets[:1], obstacles, up, neighbours=paths)
                   - mpc_cost(spec, state[:1], targets[:1], obstacles, down, neighbours=paths)) / (2 * step)
        assert grad[index] == pytest.approx(numeric, rel=1e-4, abs=1e-5)


def test_one_vehicle_gets_slsqps_plan_bit_for_bit():
    spec = CostSpec()
    state, targets, obstacles, warm = random_problem(np.random.default_rng(7), 1, 3, 20)
    problem = Problem(state, targets, obstacles)
    alone = make_solver("slsqp", spec, LOWER, UPPER).solve(problem, warm)
    local = _local(sweeps=1).solve(problem, warm)
    assert np.array_equal(local.controls, alone.controls)
    assert local.cost == alone.cost and local.status == alone.status


def test_vehicles_out_of_each_others_reach_solve_alone_and_agree_with_the_scene():
    # Three vehicles 60 m apart: no pair term is active on any plan, so the scene's problem is
    # separable, and each block is that vehicle's own problem.
    spec = CostSpec()
    state = np.array([[0.0, 0.0, 0.0, 1.0], [60.0, 0.0, 1.0, 0.5], [0.0, 60.0, -2.0, 2.0]])
    targets = state[:, :3] + np.array([[8.0, 3.0, 0.5], [-5.0, 6.0, 0.0], [4.0, -7.0, 1.0]])
    obstacles = np.array([[4.0, 1.0, 0.8]])
    warm = np.zeros((20, 3, 2))
    local = _local(radius=100.0, sweeps=1).solve(Problem(state, targets, obstacles), warm)
    slsqp = make_solver("slsqp", spec, LOWER, UPPER)
    for i in range(3):
        alone = slsqp.solve(Problem(state[i : i + 1], targets[i : i + 1], obstacles), warm[:, i : i + 1])
        assert np.array_equal(local.controls[:, i], alone.controls[:, 0])
    scene = slsqp.solve(Problem(state, targets, obstacles), warm)
    assert local.cost == pytest.approx(mpc_cost(spec, state, targets, obstacles, local.controls))
    # the same minimum up to SLSQP's stopping rule (the scene's 120 variables hit maxiter)
    assert local.cost == pytest.approx(scene.cost, rel=5e-3)
    assert np.abs(local.controls[0] - scene.controls[0]).max() < 0.05


def test_each_pass_lowers_the_scenes_cost():
    # Block coordinate descent on one shared J: a pass can only lower it.
    spec = CostSpec()
    rng = np.random.default_rng(11)
    for _ in range(3):
        state, targets, obstacles, warm = random_problem(rng, 5, 2, 20)
        state[:, :2] *= 0.5
        problem = Problem(state, targets, obstacles)
        costs = [mpc_cost(spec, state, targets, obstacles, warm)] + [
            _local(sweeps=k).solve(problem, warm).cost for k in (1, 2, 3)]
        assert all(later <= earlier + 1e-9 for earlier, later in zip(costs, costs[1:])), costs
        assert costs[-1] < 0.9 * costs[0]


def test_a_block_solve_worse_than_its_start_is_not_kept():
    # SLSQP stopped by maxiter may return a point above its start; the pass keeps the start.
    state, targets, obstacles, warm = random_problem(np.random.default_rng(2), 3, 1, 10)
    local = _local(sweeps=1)
    honest = local.vehicle.solve

    def worse_for_vehicle_1(block, start):
        answer = honest(block, start)
        if block.state[0, 0] == state[1, 0]:  # vehicle 1: full throttle, full left, at a higher cost
            answer.controls = np.broadcast_to(UPPER, start.shape).copy()
            answer.cost = local.vehicle.cost(block, answer.controls)
            assert answer.cost > local.vehicle.cost(block, start)
        return answer

    local.vehicle.solve = worse_for_vehicle_1
    plan = local.solve(Problem(state, targets, obstacles), warm).controls
    np.testing.assert_array_equal(plan[:, 1], np.clip(warm[:, 1], LOWER, UPPER))
    assert not np.array_equal(plan[:, 0], np.clip(warm[:, 0], LOWER, UPPER))


def test_a_radius_keeps_the_vehicles_within_it_now():
    state = np.zeros((5, 4))
    state[:, 0] = [0.0, 3.0, 10.0, 25.0, 40.0]
    groups = _local(radius=10.0).neighbourhoods(state, 20)
    brute = [[j for j in range(5) if j != i and abs(state[i, 0] - state[j, 0]) <= 10.0] for i in range(5)]
    assert [g.tolist() for g in groups] == brute


def test_the_default_neighbourhood_leaves_out_only_pairs_that_cannot_meet():
    # Random plans, the extreme ones included, never bring a left-out pair within the pair margin,
    # and the reach bound is tight: full throttle straight ahead travels all but the decay's share.
    spec, horizon = CostSpec(), 20
    local = _local()
    rng = np.random.default_rng(4)
    state = np.column_stack([rng.uniform(-60, 60, 12), rng.uniform(-60, 60, 12),
                             rng.uniform(-np.pi, np.pi, 12), rng.uniform(-3, 3, 12)])
    groups = local.neighbourhoods(state, horizon)
    apart = [(i, j) for i in range(12) for j in range(12) if i != j and j not in groups[i]]
    assert apart and any(len(g) for g in groups)
    plans = rng.uniform(LOWER, UPPER, (400, horizon, 12, 2))
    plans[:2, ..., 1] = 0.0
    plans[0, ..., 0], plans[1, ..., 0] = UPPER[0], LOWER[0]  # straight, full throttle / full brake
    paths = np.stack([predicted_states(spec.model, state, plan)[..., :2] for plan in plans])
    for i, j in apart:
        closest = np.hypot(*(paths[:, :, i] - paths[:, :, j]).transpose(2, 0, 1)).min()
        assert closest >= spec.weights.vehicle_margin
    travelled = np.hypot(*(paths[0, -1] - state[:, :2]).T)
    reach = local.reach(state, horizon)
    assert np.all(travelled <= reach + 1e-9) and np.all(travelled[state[:, 3] > 0] > 0.8 * reach[state[:, 3] > 0])


def test_the_radius_decides_which_pairs_a_vehicle_sees():
    # Two vehicles heading at each other 12 m apart: with a radius of 5 m neither sees the
    # other, and each drives straight at its target as if alone; with 20 m they avoid each other.
    spec = CostSpec()
    state = np.array([[0.0, 0.0, 0.0, 3.0], [12.0, 0.0, np.pi, 3.0]])
    targets = np.array([[24.0, 0.0, 0.0], [-12.0, 0.0, np.pi]])
    problem, warm = Problem(state, targets, np.zeros((0, 3))), np.zeros((20, 2, 2))
    blind = _local(radius=5.0, sweeps=1).solve(problem, warm)
    seeing = _local(radius=20.0, sweeps=2).solve(problem, warm)
    alone = make_solver("slsqp", spec, LOWER, UPPER).solve(
        Problem(state[:1], targets[:1], np.zeros((0, 3))), warm[:, :1])
    assert np.array_equal(blind.controls[:, 0], alone.controls[:, 0])
    gap = lambda plan: np.hypot(*(predicted_states(spec.model, state, plan)[:, 0, :2]  # noqa: E731
                                  - predicted_states(spec.model, state, plan)[:, 1, :2]).T).min()
    assert gap(seeing.controls) > gap(blind.controls) + 0.5
    assert seeing.cost < blind.cost


def test_only_the_analytic_slsqp_takes_fixed_neighbours():
    with pytest.raises(ValueError, match="needs a solver that takes fixed neighbours .slsqp., not slsqp_fd"):
        LocalSolver(make_solver("slsqp_fd", CostSpec(), LOWER, UPPER))
    state, targets, obstacles, warm = random_problem(np.random.default_rng(1), 1, 0, 5)
    problem = Problem(state, targets, obstacles, np.zeros((5, 2, 2)))
    for name in ("slsqp_fd", "legacy", "ipopt"):
        with pytest.raises(ValueError, match=f"solver {name} takes no fixed neighbours"):
            make_solver(name, CostSpec(), LOWER, UPPER).solve(problem, warm)
    with pytest.raises(ValueError, match=r"neighbours must be \(5, K, 2\)"):
        make_solver("slsqp", CostSpec(), LOWER, UPPER).solve(
            Problem(state, targets, obstacles, np.zeros((4, 2, 2))), warm)


def test_params_pick_the_local_expert_and_reject_another_solver_for_it():
    local = ExpertParams(solver="slsqp", scope="local", local={"radius": 12.0, "sweeps": 3})
    solver = solver_from_params(local, WorldParams())
    assert isinstance(solver, LocalSolver) and (solver.radius, solver.sweeps) == (12.0, 3)
    assert solver_from_params(local, WorldParams(), "ipopt").name == "ipopt"
    with pytest.raises(ValueError, match="scope local solves each vehicle's problem with slsqp"):
        ExpertParams(scope="local")


def test_the_label_fingerprint_ignores_the_local_keys_under_scope_scene(tmp_path):
    from default_params import default_params_raw

    from multinav.expert.labeling import label_settings
    from multinav.params import parse_params

    raw = default_params_raw(tmp_path)

    def settings(**expert):
        return label_settings(parse_params({**raw, "expert": {**raw["expert"], **expert}}))["expert"]

    assert "scope" not in settings() and settings() == settings(local={"radius": 3.0})
    local = {"solver": "slsqp", "scope": "local"}
    assert settings(**local) != settings(**local, local={"radius": 3.0})
    assert settings(**local) != settings(solver="slsqp")


def test_a_local_expert_rollout_crosses_two_routes_at_the_pair_margin():
    # Two routes that cross at right angles, the second vehicle two metres behind: the local
    # expert brings both home and, like the scene's expert, keeps them at the 5 m pair margin.
    from multinav.params import LabelParams

    expert = ExpertParams(solver="slsqp", scope="local")
    starts = np.array([[-10.0, 0.0, 0.0, 0.0], [0.0, -12.0, np.pi / 2, 0.0]])
    targets = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, np.pi / 2]])
    scenario = Scenario(starts=starts, targets=targets, obstacles=np.zeros((0, 3)))
    label = LabelParams(steps=60, noise={"enabled": False})
    run = rollout_expert(scenario, solver_from_params(expert, WorldParams()), expert.horizon, label,
                         trajectory_rng(0, 0))
    positions = np.concatenate([run.states[..., :2], run.final_state[None, :, :2]])
    gap = np.hypot(*(positions[:, 0] - positions[:, 1]).T)
    assert gap.min() > 0.95 * expert.weights.vehicle_margin
    assert gap.min() < 1.05 * expert.weights.vehicle_margin  # the routes do meet
    assert run.success


def test_the_update_rule_reaches_the_local_expert_and_changes_its_plans():
    # Jacobi holds every other vehicle at the plans of the pass before, Gauss-Seidel at the latest:
    # on vehicles close enough to interact the two passes end at different plans.
    plans = {}
    for update in ("gauss_seidel", "jacobi"):
        expert = ExpertParams(solver="slsqp", scope="local", local={"update": update})
        solver = solver_from_params(expert, WorldParams())
        assert solver.update == update
        state, targets, obstacles, warm = random_problem(np.random.default_rng(11), 4, 1, 20)
        state[:, :2] *= 0.3  # crowd the vehicles
        plans[update] = solver.solve(Problem(state, targets, obstacles), warm).controls
    assert np.abs(plans["gauss_seidel"] - plans["jacobi"]).max() > 1e-3
