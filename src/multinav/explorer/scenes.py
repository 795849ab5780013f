"""Scenes as the explorer's page sends them, checked before any work.

A scene is JSON: ``{"states": [[x, y, psi, v], ...], "targets": [[x, y, psi], ...],
"obstacles": [[x, y, r], ...]}``, one row per vehicle (states, targets) and per obstacle. The
page edits it (drags, rotations, radii, speeds); :func:`scene_from_json` refuses what the
evaluator's layout cannot hold, naming the first problem:

- a shape or a number that is not finite;
- no vehicle, or more than the layout's sampler can place (:meth:`LayoutParams.vehicle_capacity`);
- a vehicle, target or obstacle outside the arena: the square of half side :func:`arena_extent`;
- an obstacle radius outside (0, ``MAX_RADIUS``], a speed beyond the bicycle model's top speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multinav.params import LayoutParams, WorldParams
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.scenarios import Scenario

MAX_RADIUS = 10.0
"""Largest obstacle radius the page may set, in m (the samplers draw 1 to 3 m)."""
MARGIN = 10.0
"""How far past the samplers' widest window a scene may reach, in m."""


class SceneError(ValueError):
    """A scene the explorer cannot run, with the reason."""


@dataclass(frozen=True)
class Scene:
    """One scene at one state: ``states`` (N, 4), ``targets`` (N, 3), ``obstacles`` (M, 3)."""

    states: np.ndarray
    targets: np.ndarray
    obstacles: np.ndarray

    @classmethod
    def of(cls, scenario: Scenario) -> Scene:
        return cls(scenario.starts.copy(), scenario.targets.copy(), scenario.obstacles.reshape(-1, 3).copy())

    def batch(self) -> SceneBatch:
        """A batch of this one scene (its current states as the start states)."""
        return SceneBatch.from_scenarios([Scenario(self.states, self.targets, self.obstacles)])

    def to_json(self) -> dict:
        return {"states": self.states.tolist(), "targets": self.targets.tolist(),
                "obstacles": self.obstacles.tolist()}  # fmt: skip


def arena_extent(layout: LayoutParams) -> float:
    """Half side (m) of the square centred on the origin that holds every scene of ``layout``: the
    widest sampler window (the independent square, or the collision starts plus the targets' reach
    and shift) and ``MARGIN``."""
    collision = layout.start_half_width + layout.target_reach + layout.scene_shift
    return max(layout.normal_half_width, collision) + MARGIN


def _rows(raw, name: str, width: int) -> np.ndarray:
    try:
        rows = np.asarray(raw if raw is not None else [], dtype=float)
    except (TypeError, ValueError):
        raise SceneError(f"{name}: not a list of numbers") from None
    if rows.size == 0:
        return np.zeros((0, width))
    if rows.ndim != 2 or rows.shape[1] != width:
        raise SceneError(f"{name}: expected rows of {width} numbers, got shape {list(rows.shape)}")
    if not np.isfinite(rows).all():
        raise SceneError(f"{name}: holds a number that is not finite")
    return rows


def scene_from_json(raw, layout: LayoutParams, world: WorldParams) -> Scene:
    """The checked :class:`Scene` of ``raw`` in ``layout``'s arena (see the module docstring)."""
    if not isinstance(raw, dict):
        raise SceneError("a scene is an object with states, targets and obstacles")
    states, targets = _rows(raw.get("states"), "states", 4), _rows(raw.get("targets"), "targets", 3)
    obstacles = _rows(raw.get("obstacles"), "obstacles", 3)
    n = len(states)
    if n == 0:
        raise SceneError("the scene has no vehicle")
    if len(targets) != n:
        raise SceneError(f"{n} vehicles but {len(targets)} targets")
    capacity = layout.vehicle_capacity()
    if n > capacity:
        raise SceneError(f"{n} vehicles: this layout holds at most {capacity}")
    extent = arena_extent(layout)
    for name, rows in (("vehicle", states), ("target", targets), ("obstacle", obstacles)):
        outside = np.flatnonzero(np.abs(rows[:, :2]).max(1) > extent) if len(rows) else []
        if len(outside):
            i = int(outside[0])
            x, y = rows[i, :2]
            raise SceneError(f"{name} {i} at ({x:.1f}, {y:.1f}) m lies outside the arena (±{extent:.0f} m)")
    bad = np.flatnonzero((obstacles[:, 2] <= 0) | (obstacles[:, 2] > MAX_RADIUS)) if len(obstacles) else []
    if len(bad):
        raise SceneError(f"obstacle {int(bad[0])}: radius {obstacles[bad[0], 2]:g} m is outside (0, {MAX_RADIUS:g}]")
    top = BicycleModel.from_params(world).top_speed
    fast = np.flatnonzero(np.abs(states[:, 3]) > top)
    if len(fast):
        raise SceneError(f"vehicle {int(fast[0])}: speed {states[fast[0], 3]:g} m/s is beyond the top speed {top:g}")
    return Scene(states, targets, obstacles)
