"""State noise of the expert rollouts (ORIGINAL_IMPLEMENTATION.md section 3.7).

After the dynamics of step t = 1..T, every vehicle's state [x, y, psi, v] receives independent
Gaussian noise N(0, (sigma * scale_t)^2) with

    scale_t = b - q_t,   q_t = t / T  for t >= t0,   q_t = 1  for t < t0,

where b is drawn once per trajectory uniformly from ``base_offsets`` ({1.0, 1.001}) and t0 is
``noise_free_steps`` (10). So steps 1..t0-1 carry no noise (scale 0 or 0.001) and from t0 the
scale falls linearly to about zero at t = T. The decay is by time index, not by distance to the
goal, and the speed is perturbed too: both as in the original. The noisy state is what the next
solve starts from, so the noise accumulates like a random walk.
"""

from __future__ import annotations

import numpy as np

from multinav.params import NoiseParams


def noise_scale(t: int, steps: int, base: float, noise_free_steps: int) -> float:
    """scale_t of the module docstring for step ``t`` (1-based) of ``steps``."""
    q = t / steps if t >= noise_free_steps else 1.0
    return base - q


class StateNoise:
    """The noise process of one trajectory, drawn from its own generator."""

    def __init__(self, params: NoiseParams, steps: int, rng: np.random.Generator):
        self.params, self.steps, self.rng = params, steps, rng
        self.sigma = np.asarray(params.sigma, dtype=float)
        self.base = float(rng.choice(np.asarray(params.base_offsets, dtype=float)))

    def scale(self, t: int) -> float:
        return noise_scale(t, self.steps, self.base, self.params.noise_free_steps)

    def __call__(self, t: int, states: np.ndarray) -> np.ndarray:
        """``states`` (N, 4) after step ``t`` plus this step's noise (unchanged if disabled)."""
        if not self.params.enabled:
            return states
        return states + self.rng.normal(size=states.shape) * (self.sigma * self.scale(t))
