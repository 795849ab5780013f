"""Analytic controllers that follow the policy protocol of :mod:`multinav.evaluation.closed_loop`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel, wrap_angle


@dataclass(frozen=True)
class GoalSeekingPolicy:
    """Each vehicle drives toward its own target, ignoring every other vehicle and obstacle.

    It aims at a point behind the target along the target heading h*, so the vehicle tends to
    arrive roughly aligned:

        p_aim = p* - lead * min(d, reach) * h*,          d = |p* - p|
        e     = wrap(atan2(p_aim - p) - psi)              (bearing error)
        delta = clip(steer_gain * e)
        v_ref = min(cruise_speed, speed_gain * d) * max(cos e, creep)   (0 within arrive_radius)
        a     = clip((v_ref - beta v) / (gamma dt))       (reach v_ref in one step if the pedal allows)

    A proportional, forward-only pursuit controller: a deterministic baseline for tests and an
    "ignore everyone" lower bar beside the learned models. Since vehicles never react to each
    other, it also serves as its own vehicle-edges-removed variant for step efficiency.
    """

    model: BicycleModel = field(default_factory=BicycleModel.default)
    cruise_speed: float = 4.0
    speed_gain: float = 0.4
    steer_gain: float = 3.0
    lead: float = 0.5
    reach: float = 8.0
    arrive_radius: float = 0.6
    creep: float = 0.3
    """Speed fraction kept while the aim point is behind, so the vehicle turns instead of halting."""

    def __call__(self, batch: SceneBatch) -> np.ndarray:
        pos, psi, v = batch.states[..., :2], batch.states[..., 2], batch.states[..., 3]
        goal, goal_psi = batch.targets[..., :2], batch.targets[..., 2]
        dist = np.linalg.norm(goal - pos, axis=-1)
        heading = np.stack([np.cos(goal_psi), np.sin(goal_psi)], -1)
        aim = goal - (self.lead * np.minimum(dist, self.reach))[..., None] * heading
        to_aim = aim - pos
        err = wrap_angle(np.arctan2(to_aim[..., 1], to_aim[..., 0]) - psi)
        v_ref = np.minimum(self.cruise_speed, self.speed_gain * dist) * np.maximum(np.cos(err), self.creep)
        v_ref = np.where(dist < self.arrive_radius, 0.0, v_ref)
        m = self.model
        pedal = (v_ref - m.velocity_decay * v) / (m.pedal_gain * m.dt)
        controls = np.stack([pedal, self.steer_gain * err], -1)
        return np.where(batch.vehicle_mask[..., None], m.clip_control(controls), 0.0)
