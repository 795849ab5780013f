"""Vehicle footprints and exact collision tests, batched over any leading shape (numpy).

A vehicle is a rectangle of length 2.5 m along its heading and width 1.0 m, centred on its
reference point (ORIGINAL_IMPLEMENTATION.md section 2.2). Obstacles are discs. Touching counts as a
collision in both tests.

- Rectangle-rectangle: separating-axis theorem. Two convex polygons are disjoint iff their
  projections onto some edge normal of either polygon are disjoint; for rectangles the candidate
  axes are the two body axes of each. Intervals that only touch are *not* separated.
- Rectangle-disc: the distance from the disc centre to the rectangle is
  ``|max(|p_local| - half_extents, 0)|`` with ``p_local`` the centre in the body frame; the pair
  collides iff that distance is at most the radius.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Footprint:
    """A vehicle's rectangle: ``length`` along the heading, ``width`` across it (metres)."""

    length: float
    width: float

    @classmethod
    def default(cls) -> Footprint:
        """The footprint of the ``world`` block's defaults (the paper's), stated there only."""
        from multinav.params.world import WorldParams

        return cls.from_params(WorldParams())

    @classmethod
    def from_params(cls, world) -> Footprint:
        """The footprint of a :class:`multinav.params.WorldParams` block."""
        return cls(length=world.vehicle_length, width=world.vehicle_width)

    @property
    def half_extents(self) -> np.ndarray:
        return np.array([self.length / 2, self.width / 2])

    def corners(self, pose: np.ndarray) -> np.ndarray:
        """Corners (..., 4, 2) of rectangles at ``pose`` (..., 3) = [x, y, psi], counter-clockwise."""
        hl, hw = self.length / 2, self.width / 2
        body = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (..., 2, 2)
        return pose[..., None, :2] + np.einsum("...ij,kj->...ki", rot, body)

    def overlaps(self, pose_a: np.ndarray, pose_b: np.ndarray) -> np.ndarray:
        """Whether rectangles at ``pose_a`` and ``pose_b`` (broadcast, ..., 3) intersect."""
        pose_a, pose_b = np.broadcast_arrays(pose_a, pose_b)
        corners_a, corners_b = self.corners(pose_a), self.corners(pose_b)
        axes = np.concatenate([_body_axes(pose_a[..., 2]), _body_axes(pose_b[..., 2])], -2)
        proj_a = np.einsum("...kj,...aj->...ak", corners_a, axes)  # (..., 4 axes, 4 corners)
        proj_b = np.einsum("...kj,...aj->...ak", corners_b, axes)
        separated = (proj_a.max(-1) < proj_b.min(-1)) | (proj_b.max(-1) < proj_a.min(-1))
        return ~separated.any(-1)

    def distance_to_point(self, pose: np.ndarray, point: np.ndarray) -> np.ndarray:
        """Euclidean distance from ``point`` (..., 2) to the rectangle at ``pose`` (..., 3); 0 inside."""
        delta = point - pose[..., :2]
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        local = np.stack([c * delta[..., 0] + s * delta[..., 1], -s * delta[..., 0] + c * delta[..., 1]], -1)
        outside = np.maximum(np.abs(local) - self.half_extents, 0.0)
        return np.linalg.norm(outside, axis=-1)

    def hits_disc(self, pose: np.ndarray, center: np.ndarray, radius: np.ndarray) -> np.ndarray:
        """Whether the rectangle at ``pose`` (..., 3) touches the disc (``center`` (..., 2), ``radius``)."""
        return self.distance_to_point(pose, center) - radius <= 0.0

    def vehicle_collisions(self, poses: np.ndarray) -> np.ndarray:
        """Pairwise overlaps (..., N, N) of N vehicles at ``poses`` (..., N, 3); diagonal False."""
        hit = self.overlaps(poses[..., :, None, :], poses[..., None, :, :])
        n = poses.shape[-2]
        return hit & ~np.eye(n, dtype=bool)

    def obstacle_collisions(self, poses: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
        """Overlaps (..., N, M) of N vehicles (..., N, 3) with M discs (..., M, 3) = [x, y, r]."""
        return self.hits_disc(
            poses[..., :, None, :], obstacles[..., None, :, :2], obstacles[..., None, :, 2]
        )


def _body_axes(psi: np.ndarray) -> np.ndarray:
    """The two unit body axes (..., 2, 2) of rectangles with heading ``psi``."""
    c, s = np.cos(psi), np.sin(psi)
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)
