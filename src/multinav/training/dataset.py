"""Imitation samples: one per (trajectory, step), padded to the largest counts of the set.

A sample is the scene the expert saw (states, targets, obstacles) and the first control of its
H-step solution. Samples of every (vehicles, obstacles) combination share one padded array set, so
a minibatch mixes combinations freely; ``vehicle_mask`` and ``obstacle_mask`` mark real slots, and
every consumer ignores padding.

Obstacle nodes carry a heading feature that is random in training (ORIGINAL_IMPLEMENTATION.md
sections 5.1 and 6: the obstacle is a vehicle already at its target, at an arbitrary heading); it is
drawn once per obstacle per sample from the dataset's generator and kept in ``obstacle_heading``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from multinav.world.batch import SceneBatch
from multinav.world.dynamics import wrap_angle
from multinav.world.scenarios import pairwise_distances


@dataclass(frozen=True)
class ImitationSet:
    """S samples: ``states`` (S, N, 4), ``targets`` (S, N, 3), ``obstacles`` (S, M, 3),
    ``controls`` (S, N, 2) the expert's first control, ``trajectory`` (S,) a trajectory index,
    ``obstacle_heading`` (S, M) the random heading feature of each obstacle node."""

    states: np.ndarray
    targets: np.ndarray
    vehicle_mask: np.ndarray
    obstacles: np.ndarray
    obstacle_mask: np.ndarray
    controls: np.ndarray
    trajectory: np.ndarray
    obstacle_heading: np.ndarray

    def __post_init__(self) -> None:
        s = len(self.states)
        for f in fields(self):
            if len(getattr(self, f.name)) != s:
                raise ValueError(f"ImitationSet.{f.name}: {len(getattr(self, f.name))} rows, expected {s}")
        real = self.vehicle_mask[..., None]
        for name in ("states", "targets", "controls"):
            values = getattr(self, name)
            if not np.isfinite(np.where(real, values, 0.0)).all():
                raise ValueError(f"ImitationSet.{name}: non-finite values on real vehicle slots")

    def __len__(self) -> int:
        return len(self.states)

    def subset(self, index: np.ndarray) -> ImitationSet:
        return ImitationSet(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    def scenes(self, index: np.ndarray | slice = slice(None)) -> SceneBatch:
        return SceneBatch(
            self.states[index],
            self.targets[index],
            self.vehicle_mask[index],
            self.obstacles[index],
            self.obstacle_mask[index],
        )

    @property
    def n_trajectories(self) -> int:
        return len(np.unique(self.trajectory))

    def split(
        self, val_fraction: float, seed: int, by: str = "trajectory"
    ) -> tuple[ImitationSet, ImitationSet]:
        """Train and validation subsets.

        ``by="trajectory"`` holds out whole trajectories (no trajectory in both subsets), so
        near-identical neighbouring steps cannot leak into validation; ``by="step"`` is the
        original's split of single steps, kept to reproduce its numbers.
        """
        rng = np.random.default_rng([seed, 0x5917])
        if by == "trajectory":
            ids = np.unique(self.trajectory)
            n_val = max(1, round(val_fraction * len(ids)))
            if n_val >= len(ids):
                raise ValueError(f"cannot hold out {n_val} of {len(ids)} trajectories")
            val_ids = rng.choice(ids, n_val, replace=False)
            is_val = np.isin(self.trajectory, val_ids)
        elif by == "step":
            is_val = np.zeros(len(self), bool)
            is_val[rng.choice(len(self), max(1, round(val_fraction * len(self))), replace=False)] = True
        else:
            raise ValueError(f"unknown split {by!r}; expected 'trajectory' or 'step'")
        return self.subset(np.nonzero(~is_val)[0]), self.subset(np.nonzero(is_val)[0])

    def keep_trajectories(self, fraction: float, seed: int) -> ImitationSet:
        """A seeded share ``fraction`` of the whole trajectories, drawn within each
        (vehicles, obstacles) combination so the mix stays the same; at least one per combination."""
        if not 0 < fraction <= 1:
            raise ValueError(f"fraction must be in (0, 1], got {fraction}")
        if fraction == 1:
            return self
        rng = np.random.default_rng([seed, 0xF4AC])
        ids, first = np.unique(self.trajectory, return_index=True)
        combo = self.vehicle_mask[first].sum(1) * 1000 + self.obstacle_mask[first].sum(1)
        kept = [
            rng.choice(ids[combo == c], max(1, round(fraction * (combo == c).sum())), replace=False)
            for c in np.unique(combo)
        ]
        return self.subset(np.nonzero(np.isin(self.trajectory, np.concatenate(kept)))[0])

    def rigidly_moved(self, angle: np.ndarray, pivot: np.ndarray, shift: np.ndarray) -> ImitationSet:
        """Every sample s rotated by ``angle[s]`` about ``pivot[s]`` (S, 2), then shifted by
        ``shift[s]`` (S, 2): positions of vehicles, targets and obstacles, and both headings
        (wrapped). Speeds, radii and the controls stay: the dynamics and the expert's cost see only
        distances and heading differences, so the expert's control of the moved scene is the same."""
        c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]

        def move(points: np.ndarray) -> np.ndarray:  # (S, K, 2)
            x, y = points[..., 0] - pivot[:, :1], points[..., 1] - pivot[:, 1:]
            return np.stack([c * x - s * y, s * x + c * y], -1) + (pivot + shift)[:, None]

        states, targets, obstacles = self.states.copy(), self.targets.copy(), self.obstacles.copy()
        states[..., :2], targets[..., :2] = move(self.states[..., :2]), move(self.targets[..., :2])
        states[..., 2] = wrap_angle(self.states[..., 2] + angle[:, None])
        targets[..., 2] = wrap_angle(self.targets[..., 2] + angle[:, None])
        obstacles[..., :2] = move(self.obstacles[..., :2])
        real_v, real_o = self.vehicle_mask[..., None], self.obstacle_mask[..., None]
        return replace(
            self,
            states=np.where(real_v, states, self.states),
            targets=np.where(real_v, targets, self.targets),
            obstacles=np.where(real_o, obstacles, self.obstacles),
        )

    def augmented(self, rng: np.random.Generator, half_size: float = 25.0, min_shift: float = 10.0) -> ImitationSet:
        """A random rigid motion per sample, as in the original's (disabled) augmentation: a
        rotation by U(-pi, pi) about the centre of the bounding box of the vehicles and targets,
        then per axis a shift U(min(-min_shift, -half_size - lo), max(min_shift, half_size - hi)),
        where [lo, hi] is the rotated scene's extent: it stays on the map where it fits and moves
        at least ``min_shift`` m either way."""
        s = len(self)
        lo, hi = self._extent(with_obstacles=False)
        turned = self.rigidly_moved(rng.uniform(-np.pi, np.pi, s), (lo + hi) / 2, np.zeros((s, 2)))
        lo, hi = turned._extent(with_obstacles=True)
        shift = rng.uniform(np.minimum(-min_shift, -half_size - lo), np.maximum(min_shift, half_size - hi))
        return turned.rigidly_moved(np.zeros(s), np.zeros((s, 2)), shift)

    def _extent(self, with_obstacles: bool) -> tuple[np.ndarray, np.ndarray]:
        """Per sample, the (S, 2) lower and upper corners of the bounding box of the vehicles'
        positions and targets (and the obstacle centres)."""
        points = [self.states[..., :2], self.targets[..., :2]]
        real = [self.vehicle_mask, self.vehicle_mask]
        if with_obstacles:
            points.append(self.obstacles[..., :2])
            real.append(self.obstacle_mask)
        points, real = np.concatenate(points, 1), np.concatenate(real, 1)[..., None]
        return np.where(real, points, np.inf).min(1), np.where(real, points, -np.inf).max(1)

    @classmethod
    def concatenate(cls, parts: list[ImitationSet]) -> ImitationSet:
        """Join sets with different padding into one, padded to the largest counts."""
        n = max(p.states.shape[1] for p in parts)
        m = max(p.obstacles.shape[1] for p in parts)

        def pad(a: np.ndarray, width: int) -> np.ndarray:
            out = np.zeros((a.shape[0], width, *a.shape[2:]), a.dtype)
            out[:, : a.shape[1]] = a
            return out

        return cls(
            states=np.concatenate([pad(p.states, n) for p in parts]),
            targets=np.concatenate([pad(p.targets, n) for p in parts]),
            vehicle_mask=np.concatenate([pad(p.vehicle_mask, n) for p in parts]),
            obstacles=np.concatenate([pad(p.obstacles, m) for p in parts]),
            obstacle_mask=np.concatenate([pad(p.obstacle_mask, m) for p in parts]),
            controls=np.concatenate([pad(p.controls, n) for p in parts]),
            trajectory=np.concatenate([p.trajectory for p in parts]),
            obstacle_heading=np.concatenate([pad(p.obstacle_heading, m) for p in parts]),
        )


def random_obstacle_headings(rng: np.random.Generator, obstacle_mask: np.ndarray) -> np.ndarray:
    """Uniform headings in [-pi, pi) on real obstacle slots, 0 on padding."""
    return np.where(obstacle_mask, rng.uniform(-np.pi, np.pi, obstacle_mask.shape), 0.0)


def nearest_obstacle_gap(data: ImitationSet) -> np.ndarray:
    """(S, N) distance from each vehicle's centre to the edge of the nearest obstacle of its scene
    (centre distance minus radius); inf without obstacles and on padding."""
    centres = np.linalg.norm(data.states[:, :, None, :2] - data.obstacles[:, None, :, :2], axis=-1)
    gap = centres - data.obstacles[:, None, :, 2]
    real = data.vehicle_mask[:, :, None] & data.obstacle_mask[:, None]
    return np.where(real, gap, np.inf).min(-1, initial=np.inf)


def nearest_vehicle_distance(data: ImitationSet) -> np.ndarray:
    """(S, N) distance from each vehicle to the nearest other vehicle of its scene; inf where it
    is alone and on padding."""
    pair = data.vehicle_mask[:, :, None] & data.vehicle_mask[:, None]
    return np.where(pair, pairwise_distances(data.states[..., :2]), np.inf).min(-1)
