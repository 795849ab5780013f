"""Random MPC problems for the expert tests: vehicles, targets and obstacles close enough that
the obstacle and vehicle margin terms are active, and plans drawn inside the control box."""

from __future__ import annotations

import numpy as np

PEDAL_MAX, STEER_MAX = 1.0, 0.8


def random_problem(rng: np.random.Generator, n: int, m: int, horizon: int):
    """``state`` (N, 4), ``targets`` (N, 3), ``obstacles`` (M, 3), ``controls`` (H, N, 2)."""
    state = np.column_stack([
        rng.uniform(-6, 6, n), rng.uniform(-6, 6, n), rng.uniform(-np.pi, np.pi, n),
        rng.uniform(-1.0, 4.0, n),
    ])
    targets = np.column_stack([
        rng.uniform(-15, 15, n), rng.uniform(-15, 15, n), rng.uniform(-np.pi, np.pi, n),
    ])
    obstacles = np.column_stack([rng.uniform(-7, 7, m), rng.uniform(-7, 7, m), rng.uniform(0.5, 1.5, m)])
    controls = rng.uniform([-PEDAL_MAX, -STEER_MAX], [PEDAL_MAX, STEER_MAX], (horizon, n, 2))
    return state, targets, obstacles, controls
