"""The stillness rule that ends an episode: the expert's labelling runs and every closed-loop
evaluation use this one rule (ORIGINAL_IMPLEMENTATION.md sections 3.6 and 7.1).

Over the last W states (W = ``window``) a vehicle is still when its path length is below
``tolerance`` and its summed absolute heading change below twice that:

    sum_{k=t-W+1}^{t-1} |p_{k+1} - p_k| < tol    and    sum_{k=t-W+1}^{t-1} |wrap(psi_{k+1} - psi_k)| < 2 tol
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multinav.world.dynamics import angle_error


@dataclass(frozen=True)
class StopRule:
    """The stillness test: over ``window`` states, path length < ``tolerance`` and turning < 2 tol."""

    window: int
    tolerance: float

    @classmethod
    def default(cls) -> StopRule:
        """The stop rule of the ``evaluate`` block's defaults (the paper's), stated there only."""
        from multinav.params.evaluate import EvaluateParams

        return cls.from_params(EvaluateParams())

    @classmethod
    def from_params(cls, evaluate) -> StopRule:
        """The stop rule of a params block with ``stop_window`` and ``stop_tolerance`` (the
        ``evaluate`` block for episodes, the ``label`` block for the expert's runs)."""
        return cls(window=evaluate.stop_window, tolerance=evaluate.stop_tolerance)

    def __post_init__(self) -> None:
        if self.window < 2:
            raise ValueError(f"stop window must hold at least 2 states, got {self.window}")
        if not self.tolerance > 0:
            raise ValueError(f"stop tolerance must be positive, got {self.tolerance}")

    def still(self, moved: np.ndarray, turned: np.ndarray) -> np.ndarray:
        """Stillness from per-step motion over one window.

        ``moved`` and ``turned`` (..., W - 1, N) hold |p_{k+1} - p_k| and |wrap(psi_{k+1} - psi_k)|
        for the W - 1 steps of the window; returns (..., N).
        """
        return (moved.sum(-2) < self.tolerance) & (turned.sum(-2) < 2 * self.tolerance)


def step_motion(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-step distance and absolute turn (..., T, N) of a state history (..., T + 1, N, 4)."""
    moved = np.linalg.norm(np.diff(states[..., :2], axis=-3), axis=-1)
    turned = angle_error(states[..., 1:, :, 2], states[..., :-1, :, 2])
    return moved, turned
