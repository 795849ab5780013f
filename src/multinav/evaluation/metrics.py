"""Closed-loop metrics, computed per episode from its own states s_0..s_{T_e}.

Definitions (the paper's "Quantitative results"; ORIGINAL_IMPLEMENTATION.md section 7.2 with the
bugs of section 10 items 6 and 7 fixed: the final state is s_{T_e}, every window and rising edge
stays inside its episode):

- *reached* (vehicle i): |p_i(T_e) - p*_i| <= position tolerance (1.25 m) and
  |wrap(psi_i(T_e) - psi*_i)| <= angle tolerance (0.2 rad).
- *collision flags* at every state t = 0..T_e: per unordered vehicle pair, overlap of the two
  footprint rectangles (SAT, 1.0 x 2.5 m); per (vehicle, obstacle), rectangle-disc contact
  (:class:`~multinav.world.geometry.Footprint`). A vehicle has *collided* if any flag involving
  it is set at any state.
- *success* (vehicle i) = reached and never collided. Success-to-goal rate = successes / vehicles.
- *collision onsets* = rising edges of each pair's flag over t = 0..T_e (a flag already set at
  t = 0 counts once), so a contact lasting many steps is one collision.
  Collision rate = onsets / metres travelled, with metres = sum_i sum_{t<T_e} |p_i(t+1) - p_i(t)|.
- *settle step* S_i (vehicle i): the first state index u from which vehicle i stays still for
  good: every stop-rule window of W states starting at u' in [u, T_e - W + 1] is still
  (:class:`~multinav.evaluation.closed_loop.StopRule`). If the last window is not still (the
  episode ran out of steps while moving), S_i = T_e. For an episode ended by the stop rule,
  max_i S_i = T_e - W + 1.
- *step efficiency* (the paper's definition): the lower bound on the steps of running the vehicles
  one after another, sum_i S_i of a run of the same controller with vehicle-vehicle interaction
  removed, over the steps of the joint run, max_i S_i. Both sums run over the episodes in which
  every vehicle succeeds in the joint run and succeeds *alone* in the other: reached and never
  touched an obstacle. Contacts between vehicles of the edge-free run do not count against it,
  since in the sequential execution it bounds each vehicle drives while the others are absent
  (judging it by full success left almost no 5- and 6-vehicle episodes to average).
- *trajectory efficiency*: sum of straight start-goal distances over the metres travelled, both
  summed over successful vehicles.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from multinav.evaluation.closed_loop import Rollouts
from multinav.world.combinations import combination_counts
from multinav.world.dynamics import angle_error
from multinav.world.geometry import Footprint
from multinav.world.stopping import StopRule, step_motion

CHUNK = 256  # episodes per collision-check chunk: bounds the (E, T, pairs, 4, 2) temporaries


@dataclass(frozen=True)
class Tolerances:
    """Goal tolerances of the success test."""

    position: float
    angle: float

    @classmethod
    def default(cls) -> Tolerances:
        """The tolerances of the ``evaluate`` block's defaults, stated there only."""
        from multinav.params.evaluate import EvaluateParams

        return cls.from_params(EvaluateParams())

    @classmethod
    def from_params(cls, evaluate) -> Tolerances:
        """The tolerances of a :class:`multinav.params.EvaluateParams` block."""
        return cls(position=evaluate.position_tolerance, angle=evaluate.angle_tolerance)


@dataclass(frozen=True)
class EpisodeMetrics:
    """Per-episode results for E episodes with N vehicle slots (padded slots are all False / 0)."""

    vehicle_mask: np.ndarray  # (E, N)
    reached: np.ndarray  # (E, N)
    collided: np.ndarray  # (E, N)
    hit_obstacle: np.ndarray  # (E, N) ever in contact with a disc
    vehicle_onsets: np.ndarray  # (E,) rising edges over vehicle pairs
    obstacle_onsets: np.ndarray  # (E,) rising edges over (vehicle, obstacle) pairs
    distance: np.ndarray  # (E, N) metres travelled
    straight: np.ndarray  # (E, N) straight start-goal distance
    settle_steps: np.ndarray  # (E, N)
    steps: np.ndarray  # (E,) episode length T_e
    n_obstacles: np.ndarray  # (E,)

    @property
    def success(self) -> np.ndarray:
        return self.reached & ~self.collided & self.vehicle_mask

    @property
    def all_success(self) -> np.ndarray:
        """(E,) whether every real vehicle of the episode succeeded."""
        return (self.success | ~self.vehicle_mask).all(1)

    @property
    def alone_success(self) -> np.ndarray:
        """(E, N) reached and never touched an obstacle: success as if driving alone."""
        return self.reached & ~self.hit_obstacle & self.vehicle_mask

    @property
    def all_alone_success(self) -> np.ndarray:
        return (self.alone_success | ~self.vehicle_mask).all(1)

    @property
    def onsets(self) -> np.ndarray:
        return self.vehicle_onsets + self.obstacle_onsets

    @property
    def parallel_steps(self) -> np.ndarray:
        """(E,) steps of the joint run: the settle step of its last vehicle."""
        return np.where(self.vehicle_mask, self.settle_steps, 0).max(1)

    @property
    def sequential_steps(self) -> np.ndarray:
        """(E,) sum of the vehicles' settle steps (meaningful for a run without vehicle edges)."""
        return np.where(self.vehicle_mask, self.settle_steps, 0).sum(1)

    def __len__(self) -> int:
        return len(self.steps)

    def __getitem__(self, index) -> EpisodeMetrics:
        return EpisodeMetrics(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    @classmethod
    def concatenate(cls, parts: Sequence[EpisodeMetrics]) -> EpisodeMetrics:
        """Join episode sets with the same number of vehicle slots."""
        return cls(**{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(cls)})


def _time_valid(steps: np.ndarray, length: int) -> np.ndarray:
    return np.arange(length)[None, :] <= steps[:, None]


def _rising_edges(flags: np.ndarray) -> np.ndarray:
    """Count of False -> True transitions along axis 1 (a flag set at index 0 counts)."""
    onset = flags.copy()
    onset[:, 1:] &= ~flags[:, :-1]
    return onset


def collision_flags(
    rollouts: Rollouts, footprint: Footprint
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Contact flags at every state of every episode, real slots only.

    Returns ``pair_flags`` (E, T + 1, P) for the unordered slot pairs ``(pair_i, pair_j)`` (P,)
    and ``disc_flags`` (E, T + 1, N, M). States after an episode's end are flagged False. A
    centre-distance broad phase skips the exact tests for pairs that cannot touch.
    """
    states, scenes = rollouts.states, rollouts.scenes
    e, t1, n, _ = states.shape
    m = scenes.obstacles.shape[1]
    pair_i, pair_j = np.triu_indices(n, 1)
    pair_real = scenes.vehicle_mask[:, pair_i] & scenes.vehicle_mask[:, pair_j]
    disc_real = scenes.vehicle_mask[:, :, None] & scenes.obstacle_mask[:, None, :]
    valid = _time_valid(rollouts.steps, t1)
    reach = float(np.linalg.norm(footprint.half_extents))  # centre to corner
    pair_flags = np.zeros((e, t1, len(pair_i)), bool)
    disc_flags = np.zeros((e, t1, n, m), bool)
    for lo in range(0, e, CHUNK):
        sl = slice(lo, lo + CHUNK)
        poses = states[sl, :, :, :3]
        live = valid[sl]
        if len(pair_i):
            a, b = poses[:, :, pair_i], poses[:, :, pair_j]
            near = np.linalg.norm(a[..., :2] - b[..., :2], axis=-1) <= 2 * reach
            near &= pair_real[sl, None, :] & live[..., None]
            idx = np.nonzero(near)
            block = np.zeros(near.shape, bool)
            block[idx] = footprint.overlaps(a[idx], b[idx])
            pair_flags[sl] = block
        if m:
            obs = scenes.obstacles[sl, None, None, :, :]  # (c, 1, 1, M, 3)
            centre_gap = np.linalg.norm(poses[:, :, :, None, :2] - obs[..., :2], axis=-1)
            near = centre_gap <= obs[..., 2] + reach
            near &= disc_real[sl, None] & live[..., None, None]
            idx = np.nonzero(near)
            block = np.zeros(near.shape, bool)
            pose_idx = poses[idx[0], idx[1], idx[2]]
            disc = scenes.obstacles[sl][idx[0], idx[3]]
            block[idx] = footprint.hits_disc(pose_idx, disc[:, :2], disc[:, 2])
            disc_flags[sl] = block
    return pair_flags, disc_flags, pair_i, pair_j


def settle_steps(rollouts: Rollouts, stop: StopRule) -> np.ndarray:
    """The settle step S_i (E, N) of every vehicle (see the module docstring)."""
    moved, turned = step_motion(rollouts.states)  # (E, T, N)
    e, t, n = moved.shape
    w = stop.window
    steps = rollouts.steps
    if t < w - 1:
        return np.broadcast_to(steps[:, None], (e, n)).copy()
    # windows of W states starting at u = 0..T-W+1, shaped (E, U, W-1, N) for StopRule.still
    win_moved = np.moveaxis(sliding_window_view(moved, w - 1, axis=1), -1, -2)
    win_turned = np.moveaxis(sliding_window_view(turned, w - 1, axis=1), -1, -2)
    still = stop.still(win_moved, win_turned)  # (E, U, N)
    last = steps - w + 1  # last window start inside each episode
    u = np.arange(still.shape[1])
    inside = u[None, :] <= last[:, None]
    moving = ~still & inside[..., None]
    any_moving = moving.any(1)
    last_moving = np.where(any_moving, still.shape[1] - 1 - np.argmax(moving[:, ::-1], 1), -1)
    last_still = still[np.arange(e), np.clip(last, 0, None)]  # (E, N)
    settled = np.where(last_still & (last >= 0)[:, None], last_moving + 1, steps[:, None])
    return np.where(rollouts.scenes.vehicle_mask, settled, 0)


def episode_metrics(
    rollouts: Rollouts,
    footprint: Footprint | None = None,
    tolerances: Tolerances | None = None,
    stop: StopRule | None = None,
) -> EpisodeMetrics:
    """Per-episode metrics of ``rollouts`` (see the module docstring); defaults are the paper's."""
    footprint = footprint or Footprint.default()
    tolerances = tolerances or Tolerances.default()
    stop = stop or StopRule.default()
    scenes = rollouts.scenes
    mask = scenes.vehicle_mask
    e, n = mask.shape
    pair_flags, disc_flags, pair_i, pair_j = collision_flags(rollouts, footprint)

    hit_obstacle = disc_flags.any((1, 3))
    collided = hit_obstacle.copy()
    pair_hit = pair_flags.any(1)  # (E, P)
    for p, (i, j) in enumerate(zip(pair_i, pair_j)):
        collided[:, i] |= pair_hit[:, p]
        collided[:, j] |= pair_hit[:, p]

    final = rollouts.final_states
    goal_gap = np.linalg.norm(final[..., :2] - scenes.targets[..., :2], axis=-1)
    reached = (goal_gap <= tolerances.position) & (
        angle_error(final[..., 2], scenes.targets[..., 2]) <= tolerances.angle
    )
    moved, _ = step_motion(rollouts.states)
    return EpisodeMetrics(
        vehicle_mask=mask.copy(),
        reached=reached & mask,
        collided=collided & mask,
        hit_obstacle=hit_obstacle & mask,
        vehicle_onsets=_rising_edges(pair_flags).sum((1, 2)),
        obstacle_onsets=_rising_edges(disc_flags).sum((1, 2, 3)),
        distance=np.where(mask, moved.sum(1), 0.0),
        straight=np.where(
            mask, np.linalg.norm(scenes.states[..., :2] - scenes.targets[..., :2], axis=-1), 0.0
        ),
        settle_steps=settle_steps(rollouts, stop),
        steps=rollouts.steps.copy(),
        n_obstacles=scenes.obstacle_mask.sum(1),
    )


def _ratio(num: float, den: float) -> float | None:
    return float(num / den) if den > 0 else None


def summarize(
    joint: EpisodeMetrics,
    independent: EpisodeMetrics | None = None,
    independent_rows: np.ndarray | None = None,
) -> dict:
    """Aggregate metrics of one set of episodes (normally one combination).

    ``independent`` holds episodes ``independent_rows`` of ``joint`` (default: all of them) run
    without vehicle-vehicle interaction, for step efficiency; without it ``step_efficiency`` is
    None, as it is when no episode fully succeeds in both runs. ``collision_rate`` is None when
    no episode has a pair that could collide (one vehicle, no obstacle) or nothing moved.
    """
    if len(joint) == 0:
        raise ValueError("no episodes to summarize")
    vehicles = int(joint.vehicle_mask.sum())
    success = joint.success
    n_veh, n_obs = joint.vehicle_mask.sum(1), joint.n_obstacles
    pairs = int((n_veh * (n_veh - 1) // 2 + n_veh * n_obs).sum())
    out = {
        "episodes": len(joint),
        "success_to_goal": float(success.sum() / vehicles),
        "collision_rate": _ratio(joint.onsets.sum(), joint.distance.sum()) if pairs else None,
        "step_efficiency": None,
        "all_success_share": float(joint.all_success.mean()),
        "trajectory_efficiency": _ratio(joint.straight[success].sum(), joint.distance[success].sum()),
        "collision_onsets": int(joint.onsets.sum()),
        "distance": float(joint.distance.sum()),
        "mean_steps": float(joint.steps.mean()),
    }
    if independent is not None:
        rows = np.arange(len(joint)) if independent_rows is None else np.asarray(independent_rows, int)
        if len(rows) != len(independent):
            raise ValueError("the independent run must cover the same episodes as independent_rows")
        both = joint.all_success[rows] & independent.all_alone_success
        out["step_efficiency"] = _ratio(
            independent.sequential_steps[both].sum(), joint.parallel_steps[rows][both].sum()
        )
        out["step_efficiency_episodes"] = int(both.sum())
    return out


def headline(rows: Mapping[str, Mapping[str, float | None]], crowd: int = 3) -> dict[str, float | None]:
    """One line per model for ``dvc metrics show``: means over the rows (combinations) of
    :func:`summarize` results, each row counting once as in the paper's tables; ``success_3plus``
    over the rows with at least ``crowd`` vehicles. A mean skips rows where the metric is None."""

    def mean(metric: str, keys) -> float | None:
        values = [rows[k][metric] for k in keys if rows[k].get(metric) is not None]
        return float(np.mean(values)) if values else None

    crowded = [k for k in rows if combination_counts(k)[0] >= crowd]
    return {
        "success": mean("success_to_goal", rows),
        "success_3plus": mean("success_to_goal", crowded),
        "all_success": mean("all_success_share", rows),
        "collisions_per_m": mean("collision_rate", rows),
        "step_efficiency": mean("step_efficiency", rows),
        "rows": len(rows),
    }
