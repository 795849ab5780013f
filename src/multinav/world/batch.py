"""Padded batches of scenes with mixed vehicle and obstacle counts.

Closed-loop code steps many scenes at once. Scenes are padded to the largest vehicle count N and
obstacle count M in the batch; ``vehicle_mask`` and ``obstacle_mask`` say which slots are real.
Padded vehicle slots hold zeros and must be ignored by every consumer (metrics, graphs, policies).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from multinav.world.scenarios import Scenario


@dataclass(frozen=True)
class SceneBatch:
    """B scenes: ``states`` (B, N, 4), ``targets`` (B, N, 3), ``obstacles`` (B, M, 3) = [x, y, r]."""

    states: np.ndarray
    targets: np.ndarray
    vehicle_mask: np.ndarray
    obstacles: np.ndarray
    obstacle_mask: np.ndarray

    @property
    def size(self) -> int:
        return self.states.shape[0]

    @property
    def n_vehicles(self) -> np.ndarray:
        """Real vehicles per scene (B,)."""
        return self.vehicle_mask.sum(1)

    @property
    def n_obstacles(self) -> np.ndarray:
        return self.obstacle_mask.sum(1)

    def with_states(self, states: np.ndarray) -> SceneBatch:
        return replace(self, states=np.where(self.vehicle_mask[..., None], states, 0.0))

    def __getitem__(self, index) -> SceneBatch:
        return SceneBatch(
            self.states[index],
            self.targets[index],
            self.vehicle_mask[index],
            self.obstacles[index],
            self.obstacle_mask[index],
        )

    def trimmed(self, vehicles: int | None = None, obstacles: int | None = None) -> SceneBatch:
        """The first ``vehicles`` vehicle and ``obstacles`` obstacle slots of every scene (default:
        as many as the fullest scene uses, at least one vehicle): padding no scene needs dropped."""
        n = vehicles if vehicles is not None else max(int(self.n_vehicles.max(initial=0)), 1)
        m = obstacles if obstacles is not None else int(self.n_obstacles.max(initial=0))
        return SceneBatch(self.states[:, :n], self.targets[:, :n], self.vehicle_mask[:, :n],
                          self.obstacles[:, :m], self.obstacle_mask[:, :m])  # fmt: skip

    @classmethod
    def from_scenarios(cls, scenarios: Sequence[Scenario]) -> SceneBatch:
        """Pad ``scenarios`` into one batch, starting from their start states."""
        b = len(scenarios)
        n = max(s.n_vehicles for s in scenarios)
        m = max((s.n_obstacles for s in scenarios), default=0)
        states, targets = np.zeros((b, n, 4)), np.zeros((b, n, 3))
        obstacles = np.zeros((b, m, 3))
        vmask, omask = np.zeros((b, n), bool), np.zeros((b, m), bool)
        for i, s in enumerate(scenarios):
            states[i, : s.n_vehicles] = s.starts
            targets[i, : s.n_vehicles] = s.targets
            obstacles[i, : s.n_obstacles] = s.obstacles
            vmask[i, : s.n_vehicles] = True
            omask[i, : s.n_obstacles] = True
        return cls(states, targets, vmask, obstacles, omask)
