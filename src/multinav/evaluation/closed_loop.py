"""Batched closed-loop simulation of any controller on many scenes at once.

Policy protocol
---------------
A policy is any callable ``policy(batch: SceneBatch) -> controls`` with ``controls`` of shape
(B, N, 2) = [pedal, steering] for the B scenes of ``batch`` (its ``states`` are the current
states). Rows of padded vehicle slots (``batch.vehicle_mask`` False) are ignored. Controls are
clipped into the bicycle model's box bounds; a non-finite control on a real slot is an error.
The batch handed to the policy shrinks as episodes end (finished scenes are dropped, and trailing
all-padding slots trimmed), so a policy must not assume a fixed B or N between calls.

A policy that keeps per-scene state (an MPC expert's warm start, say) may define two optional
methods: ``start_episodes(batch)`` is called once with the full batch before the first step, and
``keep_episodes(rows)`` after episodes end, with the indices (into the previous call's batch) of
the scenes that go on.

Episodes
--------
From the start states s_0, every step applies s_{t+1} = f(s_t, u_t) with ``BicycleModel.step`` to
every real vehicle. An episode ends after at most ``max_steps`` steps, or as soon as it has more
than W states (W = ``stop_window``) and every vehicle was still over the last W states
(ORIGINAL_IMPLEMENTATION.md sections 3.6 and 7.1):

    sum_{k=t-W+1}^{t-1} |p_{k+1} - p_k| < tol    and    sum_{k=t-W+1}^{t-1} |wrap(psi_{k+1} - psi_k)| < 2 tol

with tol = ``stop_tolerance`` (:class:`multinav.world.stopping.StopRule`, the expert's rule too).
An episode that ended at step T_e keeps states s_0..s_{T_e}; in the
padded result arrays its later rows repeat s_{T_e} (frozen) and its later controls are zero, so
those rows add no motion and no new collision.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel, angle_error
from multinav.world.stopping import StopRule

Policy = Callable[[SceneBatch], np.ndarray]


@dataclass(frozen=True)
class Rollouts:
    """Closed-loop results for B scenes, padded to ``max_steps`` in time.

    ``states`` (B, T + 1, N, 4) and ``controls`` (B, T, N, 2) with T = max_steps (frozen after each
    episode's end); ``steps`` (B,) the episode lengths T_e; ``stopped`` (B,) whether the stop rule
    ended the episode (else it ran out of steps); ``scenes`` the batch the episodes started from.
    """

    states: np.ndarray
    controls: np.ndarray
    steps: np.ndarray
    stopped: np.ndarray
    scenes: SceneBatch

    @property
    def final_states(self) -> np.ndarray:
        """s_{T_e} of every episode (B, N, 4)."""
        return self.states[np.arange(len(self.steps)), self.steps]

    def __getitem__(self, index) -> Rollouts:
        return Rollouts(
            self.states[index],
            self.controls[index],
            self.steps[index],
            self.stopped[index],
            self.scenes[index],
        )


class ChunkedPolicy:
    """``policy`` called on consecutive runs of at most ``scenes`` scenes, controls concatenated.

    For a policy whose controls for one scene do not depend on the other scenes of the batch
    (every model here: the scene graphs are disjoint), the result equals one call on the whole
    batch to float32 rounding (a chunk of one combination may take the model's dense layout); it
    is only faster, because a graph of a few dozen scenes keeps the per-edge tensors of the
    forward in cache. A stateful policy (``start_episodes`` / ``keep_episodes``) sees whole
    batches by contract, so it cannot be chunked.
    """

    def __init__(self, policy: Policy, scenes: int):
        if scenes < 1:
            raise ValueError(f"chunk size must be at least 1 scene, got {scenes}")
        if hasattr(policy, "start_episodes") or hasattr(policy, "keep_episodes"):
            raise ValueError("a stateful policy (start_episodes / keep_episodes) cannot be chunked")
        self.policy, self.scenes = policy, scenes

    def __call__(self, batch: SceneBatch) -> np.ndarray:
        if batch.size <= self.scenes:
            return self.policy(batch)
        parts = [
            np.asarray(self.policy(batch[lo : lo + self.scenes]), dtype=float)
            for lo in range(0, batch.size, self.scenes)
        ]
        return np.concatenate(parts)


def chunked(policy: Policy, scenes: int | None) -> Policy:
    """``policy`` in chunks of ``scenes`` (``None``: unchanged; a stateful policy stays whole)."""
    if scenes is None or hasattr(policy, "start_episodes") or hasattr(policy, "keep_episodes"):
        return policy
    return ChunkedPolicy(policy, scenes)


def _left_aligned(batch: SceneBatch) -> bool:
    """Whether real slots precede padded ones in every scene (as ``from_scenarios`` builds them)."""
    for mask in (batch.vehicle_mask, batch.obstacle_mask):
        count = mask.sum(1)
        if mask.shape[1] and not (mask == (np.arange(mask.shape[1]) < count[:, None])).all():
            return False
    return True


def rollout(
    policy: Policy,
    batch: SceneBatch,
    model: BicycleModel,
    max_steps: int = 200,
    stop: StopRule | None = None,
) -> Rollouts:
    """Run ``policy`` in closed loop on every scene of ``batch`` (see the module docstring);
    ``stop`` defaults to the ``evaluate`` block's rule."""
    stop = stop or StopRule.default()
    if max_steps < 1:
        raise ValueError(f"max_steps must be at least 1, got {max_steps}")
    if batch.size == 0:
        raise ValueError("empty batch")
    if not batch.vehicle_mask.any(1).all():
        raise ValueError("every scene needs at least one vehicle")
    if not _left_aligned(batch):
        raise ValueError("padded slots must follow the real ones (build with SceneBatch.from_scenarios)")
    b, n = batch.vehicle_mask.shape
    mask = batch.vehicle_mask
    states = np.empty((b, max_steps + 1, n, 4))
    states[:, 0] = np.where(mask[..., None], batch.states, 0.0)
    controls = np.zeros((b, max_steps, n, 2))
    moved = np.zeros((b, max_steps, n))
    turned = np.zeros((b, max_steps, n))
    steps = np.full(b, max_steps)
    stopped = np.zeros(b, bool)
    bound = model.control_bounds
    w = stop.window

    if hasattr(policy, "start_episodes"):
        policy.start_episodes(batch)
    active = np.arange(b)
    for t in range(max_steps):
        current = states[active, t]
        scene = replace(batch[active], states=current).trimmed()
        k = scene.states.shape[1]
        u = np.asarray(policy(scene), dtype=float)
        if u.shape != (len(active), k, 2):
            raise ValueError(f"policy returned controls of shape {u.shape}, expected {(len(active), k, 2)}")
        real = mask[active, :k]
        if not np.isfinite(u[real]).all():
            raise ValueError(f"policy returned non-finite controls at step {t}")
        u = np.where(real[..., None], np.clip(u, -bound, bound), 0.0)
        nxt = np.where(real[..., None], model.step(current[:, :k], u), 0.0)
        states[active, t + 1, :k] = nxt
        states[active, t + 1, k:] = 0.0
        controls[active, t, :k] = u
        moved[active, t, :k] = np.linalg.norm(nxt[..., :2] - current[:, :k, :2], axis=-1)
        turned[active, t, :k] = angle_error(nxt[..., 2], current[:, :k, 2])
        if t + 2 > w:  # more than W states s_0..s_{t+1}
            window = slice(t + 2 - w, t + 1)
            still = stop.still(moved[active, window], turned[active, window]) | ~mask[active]
            done = still.all(-1)
            if done.any():
                steps[active[done]] = t + 1
                stopped[active[done]] = True
                if hasattr(policy, "keep_episodes"):
                    policy.keep_episodes(np.flatnonzero(~done))
                active = active[~done]
        if len(active) == 0:
            break
    # Freeze finished episodes so that padded rows carry no motion.
    after_end = np.arange(max_steps + 1)[None, :] > steps[:, None]
    final = states[np.arange(b), steps]
    states = np.where(after_end[..., None, None], final[:, None], states)
    return Rollouts(states, controls, steps, stopped, batch)
