"""Scenario samplers: start states, targets and circular obstacles (ORIGINAL_IMPLEMENTATION.md §4).

A scenario holds ``starts`` (N, 4) = [x, y, psi, v] with v = 0, ``targets`` (N, 3) = [x, y, psi]
and ``obstacles`` (M, 3) = [x, y, r]. Every draw comes from an explicit ``numpy.random.Generator``.

Vehicle layouts
    - *collision-prone* (``collision_mode`` and N > 1, section 4.1): starts uniform in a square, each
      target placed past the centre of the starts on the far side, so straight routes cross;
    - *independent* (otherwise, including every single-vehicle scene, section 4.2): starts and
      targets uniform in a larger square, targets spread about their centroid if two are closer
      than the minimum separation.

Obstacles (sections 4.4 and 4.5) are placed beside the straight start-target routes and kept only
if their edge is more than ``obstacle_clearance`` from every start and every target:
    - ``train`` placement draws candidates on both sides of the routes;
    - ``test`` placement draws them on the left side only, as the original test set does.

Rejection follows the original: a whole layout is redrawn until its minimum pairwise distance
reaches ``min_separation``, and the sampling box widens by ``widen_step`` metres every
``widen_every`` failed rounds. The test obstacles' window widens as the original's does
(``obstacle_widening: batch``): the original draws a whole batch of problems at once and counts
only the rounds in which the *batch* made no progress, so a candidate is widened late, and only
while the batch's last stragglers are redrawn. Each scenario here is drawn on its own (its seed
alone fixes it, whatever the count), with the widening of round r read from the counter of a
fixed reference batch of ``widening_batch`` problems (:func:`batch_widening`).

Whole-layout rejection is exact but hopeless for crowded scenes (20
vehicles in a 30 m square almost never come out separated), so after ``repair_after`` failed
rounds only the vehicles that violate the separation are redrawn. For the paper's counts (at most
6 vehicles) the repair step is practically never reached.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from multinav.params import LayoutParams
from multinav.world.combinations import combination_key

Placement = Literal["train", "test"]
MAX_ROUNDS = 100_000
REFERENCE_SEED = 4000
"""Seed stream of the reference batches of :func:`batch_widening` (disjoint from scenario seeds,
which are 64-bit draws of their own SeedSequence)."""


@dataclass(frozen=True)
class Scenario:
    """One layout: ``starts`` (N, 4), ``targets`` (N, 3), ``obstacles`` (M, 3)."""

    starts: np.ndarray
    targets: np.ndarray
    obstacles: np.ndarray

    @property
    def n_vehicles(self) -> int:
        return self.starts.shape[0]

    @property
    def n_obstacles(self) -> int:
        return self.obstacles.shape[0]

    @property
    def key(self) -> str:
        """Its combination, ``v{N}_o{M}``."""
        return combination_key(self.n_vehicles, self.n_obstacles)


def pairwise_distances(points: np.ndarray) -> np.ndarray:
    """Distances (..., N, N) between the rows of ``points`` (..., N, 2), +inf on the diagonal."""
    d = np.linalg.norm(points[..., :, None, :] - points[..., None, :, :], axis=-1)
    n = points.shape[-2]
    d[..., np.arange(n), np.arange(n)] = np.inf
    return d


def min_pairwise_distance(points: np.ndarray) -> float:
    return float(pairwise_distances(points).min()) if len(points) > 1 else np.inf


def _widening(rounds: int, layout: LayoutParams) -> float:
    return float(np.floor(layout.widen_step * rounds / layout.widen_every))


def _separated_points(
    rng: np.random.Generator,
    n: int,
    draw,
    layout: LayoutParams,
) -> np.ndarray:
    """Points (n, 2) from ``draw(rng, k, widen) -> (k, 2)``, pairwise at least min_separation apart."""
    points = draw(rng, n, 0.0)
    for rounds in range(1, MAX_ROUNDS):
        dist = pairwise_distances(points)
        if n < 2 or dist.min() >= layout.min_separation:
            return points
        widen = _widening(rounds, layout)
        if layout.repair_after is None or rounds < layout.repair_after:
            points = draw(rng, n, widen)
        else:
            close = np.triu(dist < layout.min_separation, 1)
            redraw = np.unique(np.nonzero(close)[1])
            points[redraw] = draw(rng, len(redraw), widen)
    raise RuntimeError(f"could not separate {n} points by {layout.min_separation} m")


def sample_collision_vehicles(
    rng: np.random.Generator, n: int, layout: LayoutParams
) -> tuple[np.ndarray, np.ndarray]:
    """Collision-prone starts (n, 4) and targets (n, 3), n >= 2 (section 4.1)."""
    if n < 2:
        raise ValueError("the collision-prone sampler needs at least two vehicles")
    w = layout.start_half_width
    starts_xy = _separated_points(
        rng, n, lambda r, k, widen: r.uniform(-(w + widen), w + widen, (k, 2)), layout
    )
    start_heading = rng.uniform(-np.pi, np.pi, n)

    center = starts_xy.mean(0)
    toward = center - starts_xy
    toward /= np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-12)
    left = np.stack([-toward[:, 1], toward[:, 0]], 1)

    targets_xy = np.empty((n, 2))
    redraw = np.arange(n)
    for rounds in range(MAX_ROUNDS):
        widen = _widening(rounds, layout)
        along = rng.uniform(0.0, layout.target_reach + widen, len(redraw))
        across = rng.normal(0.0, layout.target_lateral_sigma, len(redraw))
        targets_xy[redraw] = center + along[:, None] * toward[redraw] + across[:, None] * left[redraw]
        dist = pairwise_distances(targets_xy)
        if dist.min() >= layout.min_separation:
            break
        if layout.repair_after is None or rounds + 1 < layout.repair_after:
            redraw = np.arange(n)
        else:
            redraw = np.unique(np.nonzero(np.triu(dist < layout.min_separation, 1))[1])
    else:
        raise RuntimeError(f"could not separate {n} targets by {layout.min_separation} m")
    target_heading = rng.uniform(-np.pi, np.pi, n)

    shift = rng.uniform(-layout.scene_shift, layout.scene_shift, 2)
    starts = np.column_stack([starts_xy + shift, start_heading, np.zeros(n)])
    targets = np.column_stack([targets_xy + shift, target_heading])
    return starts, targets


def sample_independent_vehicles(
    rng: np.random.Generator, n: int, layout: LayoutParams
) -> tuple[np.ndarray, np.ndarray]:
    """Independent uniform starts (n, 4) and targets (n, 3) (section 4.2)."""
    w = layout.normal_half_width
    start = rng.uniform([-w, -w, -np.pi], [w, w, np.pi], (n, 3))
    target = rng.uniform([-w, -w, -np.pi], [w, w, np.pi], (n, 3))
    if n > 1:
        gap = min_pairwise_distance(target[:, :2])
        if gap <= layout.min_separation:
            centroid = target[:, :2].mean(0)
            factor = layout.min_separation / max(gap, 1e-9) * rng.uniform(1.0, 1.2)
            target[:, :2] = centroid + factor * (target[:, :2] - centroid)
    starts = np.column_stack([start, np.zeros(n)])
    return starts, target


def _route_frames(starts: np.ndarray, targets: np.ndarray):
    direction = targets[:, :2] - starts[:, :2]
    length = np.linalg.norm(direction, axis=1)
    unit = direction / np.maximum(length, 1e-12)[:, None]
    left = np.stack([-unit[:, 1], unit[:, 0]], 1)
    return unit, left, length


def obstacle_is_clear(
    centers: np.ndarray, radii: np.ndarray, starts: np.ndarray, targets: np.ndarray, clearance: float
) -> np.ndarray:
    """Whether each disc's edge is more than ``clearance`` from every start and target centre."""
    return _clear_of(centers, radii, np.concatenate([starts[:, :2], targets[:, :2]]), clearance)


def _clear_of(centers: np.ndarray, radii: np.ndarray, anchors: np.ndarray, clearance: float) -> np.ndarray:
    """Whether each disc (K) keeps its edge more than ``clearance`` from ``anchors``: (A, 2)
    shared by every disc, or (K, A, 2), one set per disc."""
    nearest = np.linalg.norm(centers[:, None, :] - anchors, axis=-1).min(1)
    return nearest - radii - clearance > 0


def sample_obstacles(
    rng: np.random.Generator,
    starts: np.ndarray,
    targets: np.ndarray,
    m: int,
    layout: LayoutParams,
    placement: Placement = "train",
    widening=None,
) -> np.ndarray:
    """``m`` discs (m, 3) = [x, y, r] beside the vehicles' routes (sections 4.4 and 4.5).

    ``widening(r)`` gives the test placement's widening in redraw round r (default: the
    scenario's own round count, ``obstacle_widening: scenario``)."""
    if m == 0:
        return np.zeros((0, 3))
    n = len(starts)
    unit, left, length = _route_frames(starts, targets)
    lat, margin = layout.obstacle_lateral, layout.obstacle_longitudinal_margin
    r_lo, r_hi = layout.obstacle_radius.low, layout.obstacle_radius.high

    def redrawn(vehicles: np.ndarray, widen: float) -> np.ndarray:
        """One test candidate per entry of ``vehicles``: the draws of ``candidates(1, [v], widen)``
        called for each in turn (across, along, radius from one stream, in that order), at once."""
        u = rng.random((len(vehicles), 3))
        low = -(margin + widen)
        across = 0.0 + (lat + widen) * u[:, 0]
        along = low + ((length[vehicles] + margin + widen) - low) * u[:, 1]
        radius = r_lo + (r_hi - r_lo) * u[:, 2]
        center = starts[vehicles, :2] + along[:, None] * unit[vehicles] + across[:, None] * left[vehicles]
        return np.column_stack([center, radius])

    def candidates(k_per_vehicle: int, vehicles: np.ndarray, widen: float):
        k = len(vehicles) * k_per_vehicle
        veh = np.repeat(vehicles, k_per_vehicle)
        if placement == "train":
            half = k_per_vehicle // 2
            side = np.tile(np.r_[-np.ones(half), np.ones(k_per_vehicle - half)], len(vehicles))
            across = side * rng.uniform(0.0, lat + widen, k)
        else:
            across = rng.uniform(0.0, lat + widen, k)
        along = rng.uniform(-(margin + widen), length[veh] + margin + widen)
        radius = rng.uniform(r_lo, r_hi, k)
        center = starts[veh, :2] + along[:, None] * unit[veh] + across[:, None] * left[veh]
        return np.column_stack([center, radius])

    if placement == "train":
        # Section 4.4: 2m candidates per vehicle, keep the clear ones, pick without replacement.
        chosen: list[np.ndarray] = []
        for _ in range(MAX_ROUNDS):
            cand = candidates(2 * m, np.arange(n), 0.0)
            ok = cand[obstacle_is_clear(cand[:, :2], cand[:, 2], starts, targets, layout.obstacle_clearance)]
            take = min(len(ok), m - sum(len(c) for c in chosen))
            chosen.append(ok[rng.choice(len(ok), take, replace=False)])
            if sum(len(c) for c in chosen) == m:
                return np.concatenate(chosen)
        raise RuntimeError(f"could not place {m} obstacles")

    # Section 4.5: one candidate per (vehicle, slot); redraw the invalid ones (widening), then
    # choose m of the n*m candidates.
    veh = np.repeat(np.arange(n), m)
    cand = candidates(m, np.arange(n), 0.0)
    bad = ~obstacle_is_clear(cand[:, :2], cand[:, 2], starts, targets, layout.obstacle_clearance)
    for rounds in range(1, MAX_ROUNDS):
        if not bad.any():
            return cand[rng.choice(len(cand), m, replace=False)]
        widen = widening(rounds) if widening is not None else _widening(rounds, layout)
        redo = np.nonzero(bad)[0]
        fresh = redrawn(veh[redo], widen)
        cand[redo] = fresh
        bad[redo] = ~obstacle_is_clear(fresh[:, :2], fresh[:, 2], starts, targets, layout.obstacle_clearance)
    raise RuntimeError(f"could not place {m} obstacles")


def original_batch_obstacles(
    rng: np.random.Generator,
    starts: np.ndarray,
    targets: np.ndarray,
    m: int,
    layout: LayoutParams,
) -> tuple[np.ndarray, np.ndarray]:
    """The original's test obstacles for a whole batch of problems ``starts`` (B, N, 4),
    ``targets`` (B, N, 3), and its shared widening counter f at every redraw round.

    One candidate per (problem, vehicle, slot); every invalid one is redrawn each round with the
    window widened by floor(3 f / 100), where f grows by one on each round after which the batch
    holds no fewer invalid candidates than before; then m of each problem's N m candidates are
    chosen. Returns obstacles (B, m, 3) and f at rounds 1..R (R: the round that placed the batch's
    last candidate)."""
    batch, n = starts.shape[:2]
    flat_starts = starts.reshape(-1, 4)
    unit, left, length = _route_frames(flat_starts, targets.reshape(-1, 3))
    anchors = np.concatenate([starts[..., :2], targets[..., :2]], 1)  # (B, 2N, 2)
    route = np.repeat(np.arange(batch * n), m)  # each candidate's (problem, vehicle)
    owner = route // n
    lat, margin = layout.obstacle_lateral, layout.obstacle_longitudinal_margin
    cand = np.empty((len(route), 3))

    def draw(index, widen):
        r = route[index]
        across = rng.uniform(0.0, lat + widen, len(index))
        along = rng.uniform(-(margin + widen), length[r] + margin + widen)
        radius = rng.uniform(layout.obstacle_radius.low, layout.obstacle_radius.high, len(index))
        cand[index, :2] = flat_starts[r, :2] + along[:, None] * unit[r] + across[:, None] * left[r]
        cand[index, 2] = radius
        return ~_clear_of(cand[index, :2], radius, anchors[owner[index]], layout.obstacle_clearance)

    bad = np.nonzero(draw(np.arange(len(route)), 0.0))[0]
    counter, history = 0, []
    while len(bad):
        history.append(counter)
        still = bad[draw(bad, _widening(counter, layout))]
        counter += len(still) >= len(bad)
        bad = still
    per_problem = cand.reshape(batch, n * m, 3)
    pick = np.stack([rng.choice(n * m, m, replace=False) for _ in range(batch)])
    return np.take_along_axis(per_problem, pick[..., None], 1), np.asarray(history, dtype=int)


ORIGINAL_MAX_VEHICLES = 6
"""The largest scenes of the original test grid. The batch rule is emulated up to this size;
larger scenes (beyond the paper, where no original rule exists and a reference batch would cost
minutes) widen per scenario."""


@lru_cache(maxsize=256)
def _reference_counter(n: int, m: int, layout: LayoutParams, collision_mode: bool) -> np.ndarray:
    """The shared counter of the reference batch of (n, m), round by round (its own fixed seeds)."""
    draw = sample_collision_vehicles if collision_mode and n > 1 else sample_independent_vehicles
    layouts = [draw(np.random.default_rng([REFERENCE_SEED, n, m, i]), n, layout)
               for i in range(layout.widening_batch)]
    _, counter = original_batch_obstacles(
        np.random.default_rng([REFERENCE_SEED, n, m]), np.stack([s for s, _ in layouts]),
        np.stack([t for _, t in layouts]), m, layout)
    return counter


def batch_widening(n: int, m: int, layout: LayoutParams, collision_mode: bool):
    """``widening(r)``: the widening (m) of redraw round r = 1, 2, ... under the original's shared
    counter, read from a reference batch of ``layout.widening_batch`` problems with ``n``
    vehicles and ``m`` obstacles; past the reference's last round the counter grows by one a
    round, as a batch that no longer improves does. The reference is drawn only when a scenario
    first reaches a round at which any counter could widen (f <= r - 1 grows by at most one a
    round), and once per process."""
    quiet = math.inf if layout.widen_step == 0 else math.ceil(layout.widen_every / layout.widen_step)

    def widening(rounds: int) -> float:
        if rounds <= quiet:
            return 0.0
        counter = _reference_counter(n, m, layout, collision_mode)
        f = counter[rounds - 1] if rounds <= len(counter) else counter[-1] + rounds - len(counter)
        return _widening(int(f), layout)

    return widening


def sample_scenario(
    rng: np.random.Generator,
    n_vehicles: int,
    n_obstacles: int,
    layout: LayoutParams,
    *,
    collision_mode: bool = True,
    placement: Placement = "train",
) -> Scenario:
    """Draw one scenario with ``n_vehicles`` vehicles and ``n_obstacles`` obstacles."""
    if n_vehicles < 1 or n_obstacles < 0:
        raise ValueError(f"need n_vehicles >= 1 and n_obstacles >= 0, got {n_vehicles}, {n_obstacles}")
    if collision_mode and n_vehicles > 1:
        starts, targets = sample_collision_vehicles(rng, n_vehicles, layout)
    else:
        starts, targets = sample_independent_vehicles(rng, n_vehicles, layout)
    widening = None
    if (placement == "test" and n_obstacles and layout.obstacle_widening == "batch"
            and n_vehicles <= ORIGINAL_MAX_VEHICLES):
        widening = batch_widening(n_vehicles, n_obstacles, layout, collision_mode)
    obstacles = sample_obstacles(rng, starts, targets, n_obstacles, layout, placement, widening)
    return Scenario(starts=starts, targets=targets, obstacles=obstacles)
