"""A tiny synthetic imitation set: real scenario layouts, labels from a smooth goal-seeking rule."""

import numpy as np

from multinav.params import LayoutParams
from multinav.training.dataset import ImitationSet, random_obstacle_headings
from multinav.world.scenarios import sample_scenario


def goal_seeking_labels(states, targets):
    """A smooth, learnable stand-in for the expert: pedal along the target bearing, steer toward it."""
    delta = targets[..., :2] - states[..., :2]
    bearing = np.arctan2(delta[..., 1], delta[..., 0]) - states[..., 2]
    bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
    distance = np.linalg.norm(delta, axis=-1)
    pedal = np.tanh(0.2 * distance) * np.cos(bearing)
    steer = 0.8 * np.tanh(2 * bearing)
    return np.stack([pedal, steer], -1)


def synthetic_set(n_trajectories=24, steps=8, seed=0) -> ImitationSet:
    rng = np.random.default_rng(seed)
    parts = []
    for t in range(n_trajectories):
        nv, no = 1 + t % 3, t % 3
        scn = sample_scenario(rng, nv, no, LayoutParams())
        states = scn.starts[None] + rng.normal(0, [3, 3, 0.5, 1], (steps, nv, 4))
        targets = np.broadcast_to(scn.targets, (steps, nv, 3)).copy()
        obstacles = np.broadcast_to(scn.obstacles, (steps, no, 3)).copy()
        omask = np.ones((steps, no), bool)
        parts.append(
            ImitationSet(
                states=states,
                targets=targets,
                vehicle_mask=np.ones((steps, nv), bool),
                obstacles=obstacles,
                obstacle_mask=omask,
                controls=goal_seeking_labels(states, targets),
                trajectory=np.full(steps, t),
                obstacle_heading=random_obstacle_headings(rng, omask),
            )
        )
    return ImitationSet.concatenate(parts)
