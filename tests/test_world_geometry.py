"""SAT and rectangle-disc tests against independent references.

The rectangle reference is brute-force point sampling made rigorous with a margin eps: if the
rectangles *shrunk* by eps share a sampled point they truly overlap; if the rectangles *grown*
by eps share no sampled point (sampled finer than eps) they are truly apart. Pairs between the two
bounds are ambiguous and skipped; they are rare.
"""

import math

import numpy as np
import pytest

from multinav.world.geometry import Footprint

FP = Footprint.default()


def _inside(points, pose, half):
    d = points - pose[:2]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    return (np.abs(lx) <= half[0]) & (np.abs(ly) <= half[1])


def _grid(pose, half, h):
    u = np.arange(-half[0], half[0] + h / 2, h)
    v = np.arange(-half[1], half[1] + h / 2, h)
    uu, vv = (a.ravel() for a in np.meshgrid(u, v))
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.column_stack([pose[0] + c * uu - s * vv, pose[1] + s * uu + c * vv])


def _sampled_overlap(a, b, half, h):
    return _inside(_grid(a, half, h), b, half).any() or _inside(_grid(b, half, h), a, half).any()


def test_sat_agrees_with_point_sampling_on_random_pairs():
    rng = np.random.default_rng(0)
    n = 3000
    a = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    b = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    got = FP.overlaps(a, b)
    eps, h = 0.02, 0.02
    half = FP.half_extents
    decided = 0
    for i in range(n):
        if _sampled_overlap(a[i], b[i], half - eps, h):
            assert got[i], i
            decided += 1
        elif not _sampled_overlap(a[i], b[i], half + eps, h):
            assert not got[i], i
            decided += 1
    assert decided > 0.97 * n
    assert 0.2 < got.mean() < 0.8  # the sample exercises both answers


def test_touching_rectangles_collide():
    # Side by side, long sides touching exactly; then end to end; then a corner on a corner.
    assert FP.overlaps(np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    assert FP.overlaps(np.array([0.0, 0.0, 0.0]), np.array([2.5, 0.0, 0.0]))
    assert FP.overlaps(np.array([0.0, 0.0, 0.0]), np.array([2.5, 1.0, 0.0]))
    assert not FP.overlaps(np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0 + 1e-9, 0.0]))
    assert not FP.overlaps(np.array([0.0, 0.0, 0.0]), np.array([2.5 + 1e-9, 0.0, 0.0]))
    # Perpendicular: the second car's long axis along y, its end touching the first's side.
    assert FP.overlaps(np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.75, math.pi / 2]))


def test_sat_is_symmetric_and_batched():
    rng = np.random.default_rng(1)
    poses = np.column_stack([rng.uniform(-4, 4, (40, 2)), rng.uniform(-np.pi, np.pi, 40)])
    hit = FP.vehicle_collisions(poses.reshape(4, 10, 3))
    assert hit.shape == (4, 10, 10)
    assert not hit[:, np.arange(10), np.arange(10)].any()
    np.testing.assert_array_equal(hit, hit.transpose(0, 2, 1))
    for b in range(4):
        for i in range(10):
            for j in range(10):
                if i != j:
                    assert hit[b, i, j] == FP.overlaps(poses[b * 10 + i], poses[b * 10 + j])


def _segment_distance(p, a, b):
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
    return np.linalg.norm(p - (a + t * (b - a)))


def _reference_disc_hit(pose, centre, radius):
    corners = FP.corners(pose)
    if _inside(centre[None], pose, FP.half_extents)[0]:
        return True, 0.0
    d = min(_segment_distance(centre, corners[k], corners[(k + 1) % 4]) for k in range(4))
    return d <= radius, d


def test_rectangle_disc_agrees_with_segment_distance():
    rng = np.random.default_rng(2)
    n = 3000
    pose = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    centre = rng.uniform(-5, 5, (n, 2))
    radius = rng.uniform(0.5, 3, n)
    got = FP.hits_disc(pose, centre, radius)
    dist = FP.distance_to_point(pose, centre)
    for i in range(n):
        ref, d = _reference_disc_hit(pose[i], centre[i], radius[i])
        assert dist[i] == pytest.approx(d, abs=1e-9)
        assert got[i] == ref
    assert 0.2 < got.mean() < 0.8


def test_disc_touching_counts():
    pose = np.array([0.0, 0.0, 0.0])
    assert FP.hits_disc(pose, np.array([0.0, 2.5]), 2.0)  # tangent to the long side
    assert FP.hits_disc(pose, np.array([3.25, 0.0]), 2.0)  # tangent to the short side
    assert not FP.hits_disc(pose, np.array([0.0, 2.5 + 1e-9]), 2.0)
    corner = np.array([1.25, 0.5]) + 2.0 * np.array([1.0, 1.0]) / math.sqrt(2)
    assert FP.hits_disc(pose, corner, 2.0 + 1e-12)
    assert not FP.hits_disc(pose, corner, 2.0 - 1e-9)


def test_obstacle_collisions_shape():
    poses = np.zeros((2, 3, 3))
    poses[:, :, 0] = [0.0, 10.0, 20.0]
    obstacles = np.array([[[10.0, 2.0, 1.5], [50.0, 0.0, 1.0]]] * 2)
    hit = FP.obstacle_collisions(poses, obstacles)
    assert hit.shape == (2, 3, 2)
    np.testing.assert_array_equal(hit[0], [[False, False], [True, False], [False, False]])
