"""Metrics on hand-made episodes with known answers, and brute-force cross-checks."""

import dataclasses
import math

import numpy as np
import pytest

from multinav.evaluation.closed_loop import Rollouts, rollout
from multinav.evaluation.metrics import (
    collision_flags,
    episode_metrics,
    settle_steps,
    summarize,
)
from multinav.evaluation.policies import GoalSeekingPolicy
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.scenarios import Scenario
from multinav.world.stopping import StopRule

FP = Footprint.default()
STOP = StopRule.default()


def _episode(paths, targets, obstacles=(), max_steps=None):
    """One hand-made episode: ``paths`` (T_e + 1, N, 3) poses; v is set to 0 throughout."""
    paths = np.asarray(paths, float)
    t_e = len(paths) - 1
    t_max = max_steps or t_e
    n = paths.shape[1]
    states = np.zeros((1, t_max + 1, n, 4))
    states[0, : t_e + 1, :, :3] = paths
    states[0, t_e + 1 :, :, :3] = paths[-1]
    scenes = SceneBatch(
        states=states[:, 0].copy(),
        targets=np.asarray(targets, float)[None],
        vehicle_mask=np.ones((1, n), bool),
        obstacles=np.asarray(obstacles, float).reshape(1, -1, 3),
        obstacle_mask=np.ones((1, len(obstacles)), bool),
    )
    return Rollouts(states, np.zeros((1, t_max, n, 2)), np.array([t_e]), np.array([True]), scenes)


def _line(start, stop, count):
    return np.linspace(start, stop, count)


def test_head_on_collision_is_counted_once():
    # Two cars drive at each other along the x axis, overlap for several steps, then come apart.
    a = np.column_stack([_line(-10, 10, 41), np.zeros(41), np.zeros(41)])
    b = np.column_stack([_line(10, -10, 41), np.zeros(41), np.full(41, math.pi)])
    ep = _episode(np.stack([a, b], 1), targets=[[10, 0, 0], [-10, 0, math.pi]])
    pair_flags, _, _, _ = collision_flags(ep, FP)
    assert pair_flags[0, :, 0].sum() >= 4  # the contact lasts several states ...
    m = episode_metrics(ep)
    assert m.vehicle_onsets[0] == 1  # ... but is one collision
    assert m.reached[0].all() and m.collided[0].all() and not m.success[0].any()
    np.testing.assert_allclose(m.distance[0], [20.0, 20.0])
    s = summarize(m)
    assert s["success_to_goal"] == 0.0
    assert s["collision_rate"] == pytest.approx(1 / 40.0)


def test_two_separate_contacts_are_two_onsets():
    # Car b waits on the road; car a touches it, backs off, and touches it again.
    xs = np.concatenate([_line(-6, -2.0, 5), _line(-2.0, -6, 5), _line(-6, -2.0, 5)])
    a = np.column_stack([xs, np.zeros(15), np.zeros(15)])
    b = np.tile([0.0, 0.0, 0.0], (15, 1))
    m = episode_metrics(_episode(np.stack([a, b], 1), targets=[[-6, 0, 0], [0, 0, 0]]))
    assert m.vehicle_onsets[0] == 2


def test_obstacle_contact_and_a_vehicle_that_reaches_its_goal():
    # Car 0 scrapes a disc of radius 1 at (5, 1.2) (edge 0.2 m above its centre line, body
    # reaches 0.5 m); car 1 drives 12 m straight to its goal and arrives aligned.
    xs = _line(0, 10, 21)
    car0 = np.column_stack([xs, np.zeros(21), np.zeros(21)])
    car1 = np.column_stack([np.full(21, 20.0), _line(0, 12, 21), np.full(21, math.pi / 2)])
    ep = _episode(
        np.stack([car0, car1], 1),
        targets=[[10, 0, 0], [20.5, 12.8, math.pi / 2 + 0.15]],
        obstacles=[[5.0, 1.2, 1.0]],
    )
    m = episode_metrics(ep)
    assert m.obstacle_onsets[0] == 1 and m.vehicle_onsets[0] == 0
    assert m.collided[0].tolist() == [True, False]
    assert m.success[0].tolist() == [False, True]  # 0.94 m and 0.15 rad off: within tolerance
    s = summarize(m)
    assert s["success_to_goal"] == 0.5 and s["all_success_share"] == 0.0
    straight = math.hypot(20.5 - 20.0, 12.8)
    assert s["trajectory_efficiency"] == pytest.approx(straight / 12.0)


@pytest.mark.parametrize(
    "target, reached",
    [
        ([1.2, 0.0, 0.0], True),
        ([0.0, 1.25, 0.19], True),
        ([1.3, 0.0, 0.0], False),
        ([0.0, 0.0, 0.21], False),
        ([0.0, 0.0, 2 * math.pi - 0.1], True),  # heading error is wrapped
    ],
)
def test_goal_tolerances_use_the_final_state(target, reached):
    # The car sits 3 m from the goal until its very last state: only s_{T_e} counts.
    path = np.zeros((6, 1, 3))
    path[:-1, 0, 0] = 3.0
    m = episode_metrics(_episode(path, targets=[target]))
    assert m.reached[0, 0] == reached


def test_settle_steps_and_step_efficiency_of_independent_vehicles():
    # Three cars drive 1 m per step for 5, 12 and 30 steps and then stand still; the episode ends
    # by the stop rule 9 steps after the last one stops.
    arrive = [5, 12, 30]
    t_e = max(arrive) + STOP.window - 1
    paths = np.zeros((t_e + 1, 3, 3))
    for i, k in enumerate(arrive):
        paths[:, i, 0] = np.minimum(np.arange(t_e + 1), k)
        paths[:, i, 1] = 10.0 * i
    targets = [[k, 10.0 * i, 0.0] for i, k in enumerate(arrive)]
    ep = _episode(paths, targets, max_steps=60)
    m = episode_metrics(ep)
    assert m.settle_steps[0].tolist() == arrive
    assert m.parallel_steps[0] == t_e - STOP.window + 1
    # vehicles that ignore each other behave identically with vehicle edges removed
    s = summarize(m, m)
    assert s["step_efficiency"] == pytest.approx(sum(arrive) / max(arrive))
    assert s["step_efficiency_episodes"] == 1
    assert summarize(m)["step_efficiency"] is None


def test_the_edge_free_run_is_judged_as_vehicles_driving_alone():
    # Two cars cross each other's path head-on and both reach their goals. In the edge-free run
    # that contact would not happen (the sequential bound runs them one at a time), so it still
    # counts for step efficiency; a disc contact in that run does not.
    a = np.column_stack([_line(-10, 10, 41), np.zeros(41), np.zeros(41)])
    b = np.column_stack([_line(10, -10, 41), np.zeros(41), np.full(41, math.pi)])
    paths = np.concatenate([np.stack([a, b], 1), np.repeat(np.stack([a, b], 1)[-1:], 10, 0)])
    crossing = episode_metrics(_episode(paths, targets=[[10, 0, 0], [-10, 0, math.pi]]))
    assert crossing.collided[0].all() and not crossing.hit_obstacle[0].any()
    assert crossing.alone_success[0].all() and not crossing.success[0].any()
    apart = dataclasses.replace(crossing, collided=np.zeros_like(crossing.collided), vehicle_onsets=np.array([0]))
    s = summarize(apart, crossing)
    assert s["step_efficiency_episodes"] == 1
    assert s["step_efficiency"] == pytest.approx(crossing.sequential_steps[0] / apart.parallel_steps[0])
    scraped = dataclasses.replace(crossing, hit_obstacle=np.array([[True, False]]))
    assert summarize(apart, scraped)["step_efficiency"] is None


def test_step_efficiency_skips_episodes_with_a_failure_in_either_run():
    rng = np.random.default_rng(7)
    scen = [_goal_scene(rng, 2) for _ in range(6)]
    res = rollout(GoalSeekingPolicy(), SceneBatch.from_scenarios(scen), BicycleModel.default(), 200)
    joint = episode_metrics(res)
    fake_ind = episode_metrics(res)
    keep = joint.all_success.copy()
    assert keep.sum() >= 2
    # knock out the first fully successful episode in the "independent" run
    first = int(np.flatnonzero(keep)[0])
    fake_ind.reached[first] = False
    keep[first] = False
    expect = joint.sequential_steps[keep].sum() / joint.parallel_steps[keep].sum()
    assert summarize(joint, fake_ind)["step_efficiency"] == pytest.approx(expect)


def test_a_vehicle_that_never_settles_counts_the_whole_episode():
    paths = np.zeros((31, 1, 3))
    paths[:, 0, 0] = np.arange(31) * 0.5  # moving to the last step
    ep = _episode(paths, targets=[[15, 0, 0]])
    assert settle_steps(ep, STOP)[0, 0] == 30


def _goal_scene(rng, n, m=0):
    starts = np.column_stack([rng.uniform(-12, 12, (n, 2)), rng.uniform(-math.pi, math.pi, n), np.zeros(n)])
    targets = np.column_stack([rng.uniform(-12, 12, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    obstacles = np.column_stack([rng.uniform(-12, 12, (m, 2)), rng.uniform(1, 3, m)])
    return Scenario(starts, targets, obstacles.reshape(m, 3))


def _crowded_rollouts():
    """Real rollouts of goal seekers that ignore each other in a small arena: many contacts."""
    rng = np.random.default_rng(11)
    counts = [(5, 3), (3, 2), (6, 0), (2, 4), (4, 1), (1, 2)] * 3
    scen = [_goal_scene(rng, n, m) for n, m in counts]
    return rollout(GoalSeekingPolicy(), SceneBatch.from_scenarios(scen), BicycleModel.default(), 200)


def test_collision_flags_and_onsets_match_brute_force():
    res = _crowded_rollouts()
    pair_flags, disc_flags, pi, pj = collision_flags(res, FP)
    m = episode_metrics(res)
    total = 0
    for e in range(len(res.steps)):
        nv, no = int(res.scenes.n_vehicles[e]), int(res.scenes.n_obstacles[e])
        prev_pair, prev_disc = {}, {}
        onsets_v = onsets_o = 0
        hit = np.zeros(nv, bool)
        for t in range(res.steps[e] + 1):
            poses = res.states[e, t, :nv, :3]
            for p, (i, j) in enumerate(zip(pi, pj)):
                if j >= nv:
                    assert not pair_flags[e, t, p]
                    continue
                f = bool(FP.overlaps(poses[i], poses[j]))
                assert pair_flags[e, t, p] == f
                onsets_v += f and not prev_pair.get(p, False)
                prev_pair[p] = f
                hit[[i, j]] |= f
            for i in range(nv):
                for o in range(no):
                    ob = res.scenes.obstacles[e, o]
                    f = bool(FP.hits_disc(poses[i], ob[:2], ob[2]))
                    assert disc_flags[e, t, i, o] == f
                    onsets_o += f and not prev_disc.get((i, o), False)
                    prev_disc[(i, o)] = f
                    hit[i] |= f
        assert m.vehicle_onsets[e] == onsets_v and m.obstacle_onsets[e] == onsets_o
        assert m.collided[e, :nv].tolist() == hit.tolist()
        total += onsets_v + onsets_o
    assert total >= 10  # the check saw real contacts


def test_settle_steps_match_their_definition_by_brute_force():
    res = _crowded_rollouts()
    got = settle_steps(res, STOP)
    w, tol = STOP.window, STOP.tolerance
    for e in range(len(res.steps)):
        t_e = res.steps[e]
        for i in range(int(res.scenes.n_vehicles[e])):
            traj = res.states[e, : t_e + 1, i]

            def still(u, traj=traj):
                seg = traj[u : u + w]
                path = sum(np.linalg.norm(seg[1:, :2] - seg[:-1, :2], axis=1))
                turn = sum(abs((d + math.pi) % (2 * math.pi) - math.pi) for d in np.diff(seg[:, 2]))
                return path < tol and turn < 2 * tol

            starts = range(t_e - w + 2)
            expect = t_e
            if still(t_e - w + 1):
                expect = min(u for u in starts if all(still(v) for v in range(u, t_e - w + 2)))
            assert got[e, i] == expect
        if res.stopped[e]:
            assert got[e, : int(res.scenes.n_vehicles[e])].max() == t_e - w + 1


def test_summary_edge_cases():
    lone = np.column_stack([_line(0, 5, 11), np.zeros(11), np.zeros(11)])[:, None]
    m = episode_metrics(_episode(lone, targets=[[5, 0, 0]]))
    s = summarize(m)
    assert s["collision_rate"] is None  # one vehicle, no obstacle: nothing can collide
    assert s["success_to_goal"] == 1.0 and s["episodes"] == 1
    with pytest.raises(ValueError, match="same episodes"):
        both = type(m).concatenate([m, m])
        summarize(both, m)


def test_headline_means_every_row_once_and_skips_missing_values():
    from multinav.evaluation.metrics import headline

    rows = {
        "v1_o0": {"success_to_goal": 1.0, "all_success_share": 1.0, "collision_rate": None, "step_efficiency": None},
        "v3_o1": {"success_to_goal": 0.5, "all_success_share": 0.25, "collision_rate": 0.02, "step_efficiency": 0.8},
        "v6_o2": {"success_to_goal": 0.2, "all_success_share": 0.0, "collision_rate": 0.04, "step_efficiency": None},
    }
    assert headline(rows) == pytest.approx({
        "success": (1.0 + 0.5 + 0.2) / 3, "success_3plus": (0.5 + 0.2) / 2, "all_success": 1.25 / 3,
        "collisions_per_m": 0.03, "step_efficiency": 0.8, "rows": 3,
    })
    assert headline({"v1_o0": rows["v1_o0"]})["success_3plus"] is None
