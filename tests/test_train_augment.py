"""Rigid-motion augmentation: the closed form of one motion, the invariants a random one keeps,
the dynamics' and the expert's equivariance that makes the labels stay valid, and training with it."""

import math
from dataclasses import replace

import numpy as np
import torch
from default_params import default_params_raw
from synthetic_labels import synthetic_set

from multinav.expert.rollout import ExpertPolicy
from multinav.models.registry import build_model
from multinav.params import ModelParams, TrainParams, parse_params
from multinav.training.loop import train_model
from multinav.training.resume import load_training_checkpoint
from multinav.world.dynamics import BicycleModel, angle_error
from multinav.world.scenarios import pairwise_distances


def test_a_quarter_turn_about_a_pivot_then_a_shift():
    data = synthetic_set(n_trajectories=3, steps=1)  # 1, 2 and 3 vehicles with 0, 1 and 2 discs
    s = len(data)
    moved = data.rigidly_moved(np.full(s, math.pi / 2), np.tile([1.0, 1.0], (s, 1)), np.tile([3.0, -2.0], (s, 1)))
    x, y = data.states[0, 0, 0], data.states[0, 0, 1]
    # (x, y) about (1, 1) by +90 degrees is (1 - (y - 1), 1 + (x - 1)); then + (3, -2)
    np.testing.assert_allclose(moved.states[0, 0, :2], [1 - (y - 1) + 3, 1 + (x - 1) - 2])
    np.testing.assert_allclose(np.cos(moved.states[0, 0, 2]), np.cos(data.states[0, 0, 2] + math.pi / 2), atol=1e-12)
    assert np.all(np.abs(moved.states[..., 2]) <= math.pi) and np.all(np.abs(moved.targets[..., 2]) <= math.pi)
    np.testing.assert_array_equal(moved.states[..., 3], data.states[..., 3])  # speeds
    np.testing.assert_array_equal(moved.obstacles[..., 2], data.obstacles[..., 2])  # radii
    np.testing.assert_array_equal(moved.controls, data.controls)
    pad_v, pad_o = ~data.vehicle_mask, ~data.obstacle_mask
    np.testing.assert_array_equal(moved.states[pad_v], data.states[pad_v])  # padding untouched
    np.testing.assert_array_equal(moved.obstacles[pad_o], data.obstacles[pad_o])


def test_a_random_motion_keeps_every_distance_and_heading_difference():
    data = synthetic_set(n_trajectories=30, steps=3)
    moved = data.augmented(np.random.default_rng(0))
    points = lambda d: np.concatenate([d.states[..., :2], d.targets[..., :2], d.obstacles[..., :2]], 1)  # noqa: E731
    real = np.concatenate([data.vehicle_mask, data.vehicle_mask, data.obstacle_mask], 1)
    for k in range(len(data)):
        a, b = points(data)[k][real[k]], points(moved)[k][real[k]]
        np.testing.assert_allclose(pairwise_distances(b), pairwise_distances(a), atol=1e-9)
    v = data.vehicle_mask
    np.testing.assert_allclose(angle_error(moved.states[..., 2], moved.targets[..., 2])[v],
                               angle_error(data.states[..., 2], data.targets[..., 2])[v], atol=1e-9)  # fmt: skip
    assert np.abs(moved.states[..., :2] - data.states[..., :2])[v].mean() > 5  # it does move the scenes
    assert not np.array_equal(data.augmented(np.random.default_rng(1)).states, moved.states)


def test_a_scene_that_fits_stays_on_the_map():
    data = synthetic_set(n_trajectories=30, steps=2)
    small = replace(data, states=data.states * [0.2, 0.2, 1, 1], targets=data.targets * [0.2, 0.2, 1],
                    obstacles=data.obstacles * [0.2, 0.2, 1])  # every scene shrunk to fit in +-5 m
    for seed in range(5):
        moved = small.augmented(np.random.default_rng(seed))
        pts = np.concatenate([moved.states[..., :2][small.vehicle_mask], moved.targets[..., :2][small.vehicle_mask],
                              moved.obstacles[..., :2][small.obstacle_mask]])  # fmt: skip
        assert np.abs(pts).max() <= 25.0 + 1e-9


def test_dynamics_and_expert_do_not_see_the_motion(tmp_path):
    params = parse_params(default_params_raw(tmp_path))
    scene = synthetic_set(n_trajectories=3, steps=1).subset(np.array([1]))  # two vehicles, one disc
    motion = (np.array([2.1]), np.array([[4.0, -3.0]]), np.array([[-7.5, 12.0]]))
    moved = scene.rigidly_moved(*motion)
    n = 2
    u = np.array([[0.7, -0.3], [-0.4, 0.5]])
    model = BicycleModel.from_params(params.world)
    states = scene.states.copy()
    states[0, :n] = model.step(scene.states[0, :n], u)  # step, then move ...
    stepped_then_moved = replace(scene, states=states).rigidly_moved(*motion).states[0, :n]
    np.testing.assert_allclose(model.step(moved.states[0, :n], u), stepped_then_moved, atol=1e-9)  # ... = move, step
    expert = ExpertPolicy.from_params(params.expert, params.world)
    a = expert.act(scene.states[0, :n], scene.targets[0, :n], scene.obstacles[0, :1])
    b = expert.act(moved.states[0, :n], moved.targets[0, :n], moved.obstacles[0, :1])
    np.testing.assert_allclose(b.control, a.control, atol=1e-4)  # the same label for the moved scene


def test_training_with_augmentation_is_seeded_and_differs_from_plain(tmp_path):
    data = synthetic_set(seed=2)
    train, val = data.split(0.25, seed=0)
    small = ModelParams(hidden=16)

    def run(name, augment):
        torch.manual_seed(0)
        cfg = TrainParams(max_epochs=2, batch_size=32, seed=0, augment=augment)
        train_model(build_model("agnn", small), train, val, cfg, tmp_path / name, arch="agnn", model_params=small,
                    data_hash="synthetic", log=lambda _: None)  # fmt: skip
        return load_training_checkpoint(tmp_path / name / "last.pt")[0].state_dict()

    a, b, plain = run("a", True), run("b", True), run("plain", False)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], plain[k]) for k in a)
