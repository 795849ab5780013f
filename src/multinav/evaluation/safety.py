"""A run-time safety filter around any policy (a named deviation, off by default).

The learned controller proposes u_i = [pedal, steering] for every vehicle i. The filter looks
``horizon`` steps ahead with every control held constant: vehicle i under each candidate c of a
small set (its own proposal first), every other vehicle j under its proposal u_j. With r the
radius of the circle around a vehicle's footprint rectangle (half its diagonal), the predicted
clearance of (i, c) is

    g_i(c) = min_{k = 1..h} min( min_{j != i} |p_i^c(k) - p_j(k)| - 2 r,
                                 min_o |p_i^c(k) - o| - rho_o - r )

over the other vehicles j and the obstacles o (centre o, radius rho_o) of the scene. A vehicle
keeps its proposal while g_i(u_i) >= ``margin``; otherwise it takes the candidate of largest
clearance, the nearest to its proposal among equals. The candidates are every pair of a pedal in
{proposal, full brake, 0} and a steering in {proposal, -s, -s/2, 0, s/2, s} (s the steering
bound). In the first of ``passes`` rounds each vehicle decides against the others' proposals; in
each later round every vehicle is checked again against the others' controls of the round
before (one batched computation a round), until no control changes.

Circles contain the rectangles, so a positive clearance is a sufficient (not a necessary) test of
no contact at the predicted states; the filter changes nothing when every vehicle's proposal keeps
its margin over the horizon.

Two run-time aids, each off unless set, act on the same call:

- ``max_speed`` c: the pedal of the proposal and of the chosen control is clipped so that the
  next speed beta v + gamma a dt stays within [-c, c] (:meth:`SafetyFilter.capped`): in crowds
  an imitation policy can accelerate beyond every speed of its training labels and not recover;
- ``goal_horizon`` R: the policy sees each target at most R m ahead, at the point R m along the
  straight line to it, heading along that line (:func:`pulled_targets`): targets beyond the
  training scenes' range are brought into it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from multinav.evaluation.closed_loop import Policy
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint


def pulled_targets(batch: SceneBatch, reach: float) -> SceneBatch:
    """``batch`` with every target farther than ``reach`` from its vehicle replaced by the point
    ``reach`` along the straight line to it, heading along that line; nearer targets as they are."""
    offset = batch.targets[..., :2] - batch.states[..., :2]
    gap = np.linalg.norm(offset, axis=-1)
    far = (gap > reach) & batch.vehicle_mask
    if not far.any():
        return batch
    unit = offset / np.maximum(gap, 1e-12)[..., None]
    targets = batch.targets.copy()
    targets[..., :2] = np.where(far[..., None], batch.states[..., :2] + reach * unit, targets[..., :2])
    targets[..., 2] = np.where(far, np.arctan2(unit[..., 1], unit[..., 0]), targets[..., 2])
    return replace(batch, targets=targets)


class SafetyFilter:
    """``policy`` with its controls replaced where the held-control prediction loses ``margin``
    (module docstring), over at most ``passes`` rounds. Callable like any policy; carries nothing
    from one call to the next (``rounds`` only reports how many rounds the last call ran)."""

    def __init__(self, policy: Policy, model: BicycleModel, footprint: Footprint, horizon: int = 5,
                 margin: float = 0.0, passes: int = 1, max_speed: float | None = None,
                 goal_horizon: float | None = None):  # fmt: skip
        if horizon < 1 or passes < 1:
            raise ValueError(f"the safety filter needs a horizon and passes of at least 1, got {horizon}, {passes}")
        for name, value in (("max_speed", max_speed), ("goal_horizon", goal_horizon)):
            if value is not None and not value > 0:
                raise ValueError(f"the safety filter's {name} must be > 0 or None, got {value}")
        self.policy, self.model, self.horizon, self.margin, self.passes = policy, model, horizon, margin, passes
        self.max_speed, self.goal_horizon = max_speed, goal_horizon
        self.radius = float(np.hypot(footprint.length / 2, footprint.width / 2))
        s = model.steer_max
        self._steers = np.array([np.nan, -s, -s / 2, 0.0, s / 2, s])  # nan: the proposal's
        self._pedals = np.array([np.nan, -model.pedal_max, 0.0])

    def __getattr__(self, name: str):
        # start_episodes / keep_episodes of a stateful policy pass through
        if name in ("start_episodes", "keep_episodes"):
            return getattr(self.policy, name)
        raise AttributeError(name)

    def candidates(self, proposal: np.ndarray) -> np.ndarray:
        """(B, N, C, 2): every candidate control of every vehicle, its proposal first."""
        pedal = np.where(np.isnan(self._pedals), proposal[..., None, 0], self._pedals)  # (B, N, P)
        steer = np.where(np.isnan(self._steers), proposal[..., None, 1], self._steers)  # (B, N, S)
        grid = np.stack(np.broadcast_arrays(pedal[..., :, None], steer[..., None, :]), -1)  # (B, N, P, S, 2)
        return grid.reshape(*proposal.shape[:2], -1, 2)

    def _held(self, states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """Positions (..., h, 2) at steps 1..h of ``states`` (..., 4) under ``controls`` (..., 2) held."""
        held = np.broadcast_to(controls[..., None, :], (*controls.shape[:-1], self.horizon, 2))
        return self.model.rollout(states, held)[..., 1:, :2]

    def _gaps(self, batch: SceneBatch, others: np.ndarray, rows: np.ndarray, vehicles: np.ndarray,
              controls: np.ndarray) -> np.ndarray:  # fmt: skip
        """g (K, C) of vehicle ``vehicles[k]`` of scene ``rows[k]`` under each of ``controls`` (K, C, 2)
        held, against ``others`` (B, N, h, 2), the held proposals' positions."""
        start = batch.states[rows, vehicles]  # (K, 4)
        mine = self._held(np.broadcast_to(start[:, None], (*controls.shape[:2], 4)), controls)  # (K, C, h, 2)
        gap = np.linalg.norm(mine[:, None] - others[rows][:, :, None], axis=-1) - 2 * self.radius  # (K, N, C, h)
        pair = batch.vehicle_mask[rows] & (np.arange(others.shape[1]) != vehicles[:, None])  # (K, N): real others
        g = np.where(pair[:, :, None, None], gap, np.inf).min(axis=(1, 3))
        if batch.obstacles.shape[1]:
            obs = batch.obstacles[rows]  # (K, M, 3)
            rho = np.linalg.norm(mine[:, :, :, None] - obs[:, None, None, :, :2], axis=-1)  # (K, C, h, M)
            edge = np.where(batch.obstacle_mask[rows][:, None, None], rho - obs[:, None, None, :, 2] - self.radius,
                            np.inf)  # fmt: skip
            g = np.minimum(g, edge.min(axis=(2, 3)))
        return g

    def clearances(self, batch: SceneBatch, proposal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The candidates (B, N, C, 2) and their predicted clearances g (B, N, C); padded vehicle
        slots get +inf."""
        cands = self.candidates(proposal)
        others = self._held(batch.states, proposal)
        rows, vehicles = np.nonzero(batch.vehicle_mask)
        g = np.full(cands.shape[:3], np.inf)
        g[rows, vehicles] = self._gaps(batch, others, rows, vehicles, cands[rows, vehicles])
        return cands, g

    def capped(self, batch: SceneBatch, controls: np.ndarray) -> np.ndarray:
        """``controls`` with each pedal clipped so that the next speed lies within +-``max_speed``
        (within the pedal bounds: above the cap, full braking); unchanged without a cap."""
        if self.max_speed is None:
            return controls
        m, v = self.model, batch.states[..., 3]
        coast, per_pedal = m.velocity_decay * v, m.pedal_gain * m.dt
        pedal = np.clip(controls[..., 0], (-self.max_speed - coast) / per_pedal, (self.max_speed - coast) / per_pedal)
        out = controls.copy()
        out[..., 0] = np.clip(pedal, -m.pedal_max, m.pedal_max)
        return out

    def __call__(self, batch: SceneBatch) -> np.ndarray:
        seen = batch if self.goal_horizon is None else pulled_targets(batch, self.goal_horizon)
        proposal = self.capped(batch, self.model.clip_control(np.asarray(self.policy(seen), dtype=float)))
        out, self.rounds = proposal, 0  # rounds: how many the last call ran
        while self.rounds < self.passes:
            self.rounds += 1
            out, changed = self._filter_pass(batch, proposal, out)
            if not changed:
                break
        return self.capped(batch, out)

    def _filter_pass(self, batch: SceneBatch, proposal: np.ndarray, current: np.ndarray) -> tuple[np.ndarray, bool]:
        """One pass: each vehicle checked against the others' ``current`` controls held; the new
        controls, and whether any changed."""
        others = self._held(batch.states, current)
        rows, vehicles = np.nonzero(batch.vehicle_mask)
        own = self._gaps(batch, others, rows, vehicles, current[rows, vehicles][:, None])[:, 0]
        unsafe = own < self.margin
        if not unsafe.any():
            return current, False
        rows, vehicles = rows[unsafe], vehicles[unsafe]  # only these vehicles try the candidates
        cands = self.candidates(proposal)[rows, vehicles]  # (K, C, 2)
        g = self._gaps(batch, others, rows, vehicles, cands)
        deviation = np.abs(cands - proposal[rows, vehicles][:, None]).sum(-1)  # ties: the nearest to the proposal
        best = np.lexsort((deviation, -g), axis=-1)[:, 0]  # largest g, then least deviation
        chosen = cands[np.arange(len(rows)), best]
        if np.array_equal(chosen, current[rows, vehicles]):
            return current, False
        out = current.copy()
        out[rows, vehicles] = chosen
        return out, True
