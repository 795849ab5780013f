"""Kinematic bicycle model, batched over any leading shape, in numpy and in torch.

State per vehicle ``[x, y, psi, v]``, control ``[pedal a, steering delta]``. One explicit Euler
step of length ``dt`` in which every right-hand side reads the *previous* state:

    x'   = x + v cos(psi) dt
    y'   = y + v sin(psi) dt
    psi' = wrap(psi + v dt tan(delta) / L)            wrap(a) = ((a + pi) mod 2 pi) - pi
    v'   = beta v + gamma a dt

with dt = 0.2 s, wheelbase L = 2 m, velocity factor beta = 0.99 and pedal gain gamma = 1
(ORIGINAL_IMPLEMENTATION.md section 2.1). There is no speed limit: at full pedal the speed settles
at gamma a dt / (1 - beta) = 20 m/s, and negative speeds (reversing) are allowed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import torch

Array = TypeVar("Array", np.ndarray, torch.Tensor)


def _xp(a: np.ndarray | torch.Tensor):
    return torch if isinstance(a, torch.Tensor) else np


def wrap_angle(angle: Array) -> Array:
    """Wrap angles to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def angle_error(a: Array, b: Array) -> Array:
    """Absolute wrapped difference |a - b| in [0, pi]."""
    return abs(wrap_angle(a - b))


@dataclass(frozen=True)
class BicycleModel:
    """Parameters of the kinematic bicycle model and its control bounds."""

    dt: float
    velocity_decay: float
    pedal_gain: float
    wheelbase: float
    pedal_max: float
    steer_max: float

    @classmethod
    def default(cls) -> BicycleModel:
        """The model of the ``world`` block's defaults (the paper's), stated there only."""
        from multinav.params.world import WorldParams

        return cls.from_params(WorldParams())

    @classmethod
    def from_params(cls, world) -> BicycleModel:
        """The model of a :class:`multinav.params.WorldParams` block."""
        return cls(dt=world.dt, velocity_decay=world.velocity_decay, pedal_gain=world.pedal_gain,
                   wheelbase=world.wheelbase, pedal_max=world.pedal_max, steer_max=world.steer_max)

    @property
    def control_bounds(self) -> np.ndarray:
        """Upper bounds ``[pedal_max, steer_max]``; the lower bounds are their negatives."""
        return np.array([self.pedal_max, self.steer_max])

    @property
    def top_speed(self) -> float:
        """Steady-state speed at full pedal."""
        return self.pedal_gain * self.pedal_max * self.dt / (1.0 - self.velocity_decay)

    def step(self, state: Array, control: Array) -> Array:
        """Advance ``state`` (..., 4) by one step under ``control`` (..., 2)."""
        xp = _xp(state)
        x, y, psi, v = (state[..., k] for k in range(4))
        pedal, steer = control[..., 0], control[..., 1]
        return xp.stack(
            [
                x + v * xp.cos(psi) * self.dt,
                y + v * xp.sin(psi) * self.dt,
                wrap_angle(psi + v * self.dt * xp.tan(steer) / self.wheelbase),
                self.velocity_decay * v + self.pedal_gain * pedal * self.dt,
            ],
            -1,
        )

    def rollout(self, state: Array, controls: Array) -> Array:
        """Apply ``controls`` (..., H, 2) from ``state`` (..., 4); returns states (..., H + 1, 4).

        The horizon axis of ``controls`` sits just before the control channels, so a joint MPC
        plan of shape (H, N, 2) is rolled out with ``state`` of shape (N, 4) via
        ``rollout(state, controls.swapaxes(0, 1))``.
        """
        xp = _xp(state)
        states = [state]
        for k in range(controls.shape[-2]):
            states.append(self.step(states[-1], controls[..., k, :]))
        return xp.stack(states, -2)

    def clip_control(self, control: Array) -> Array:
        """Clip ``control`` (..., 2) into the box bounds."""
        xp = _xp(control)
        bound = self.control_bounds
        if xp is torch:
            bound = torch.as_tensor(bound, dtype=control.dtype, device=control.device)
        return xp.clip(control, -bound, bound) if xp is np else torch.clamp(control, -bound, bound)
