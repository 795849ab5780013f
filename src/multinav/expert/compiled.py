"""The plain-loop MPC cost compiled with numba: :func:`mpc_cost_loop`'s arithmetic, batched.

:func:`~multinav.expert.cost.mpc_cost_loop` adds the terms of J one at a time: per horizon step
k one model step, then per vehicle its distance, heading and obstacle terms, then every pair, and
last the smoothness terms. :func:`loop_costs` runs exactly these IEEE operations, in that order,
for every plan of a batch, in compiled loops instead of Python ones, so each cost equals the
loop's to the bit. That is what lets the ``slsqp_fd`` solver hand SciPy's finite differences the
original's cost differences at a fraction of the time.

Two things keep it bit for bit. The tangent of the steering is taken by numpy's ``tan`` outside
the kernel (numpy's ``tan`` and the C library's differ in the last bit for about 0.5 % of
arguments; its ``cos``, ``sin`` and ``sqrt`` are the C library's, which the kernel calls). And
no ``fastmath``: no reassociation, no fused multiply-adds.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _wrap(angle):
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, nogil=True)
def _costs(state, targets, obstacles, plans, tan, model, weights, ordered, squared, eps, floor):
    dt, decay, gain, wheelbase = model
    w_dist, w_head, w_obst, obst_margin, w_pair, pair_margin, w_smooth = weights
    batch, horizon, n = plans.shape[0], plans.shape[1], plans.shape[2]
    out = np.empty(batch)
    current = np.empty((n, 4))
    for b in range(batch):
        current[:] = state
        total = 0.0
        for k in range(horizon):
            for i in range(n):
                x, y, psi, v = current[i, 0], current[i, 1], current[i, 2], current[i, 3]
                current[i, 0] = x + v * math.cos(psi) * dt
                current[i, 1] = y + v * math.sin(psi) * dt
                current[i, 2] = _wrap(psi + v * dt * tan[b, k, i] / wheelbase)
                current[i, 3] = decay * v + gain * plans[b, k, i, 0] * dt
            for i in range(n):
                dx, dy = current[i, 0] - targets[i, 0], current[i, 1] - targets[i, 1]
                total += w_dist * math.sqrt(dx * dx + dy * dy)
                total += w_head * abs(_wrap(current[i, 2] - targets[i, 2]))
                if w_obst > 0:
                    for o in range(obstacles.shape[0]):
                        ox, oy = current[i, 0] - obstacles[o, 0], current[i, 1] - obstacles[o, 1]
                        edge = math.sqrt(ox * ox + oy * oy) - obstacles[o, 2]
                        d = (0.0 if 0.0 > edge else edge) + eps
                        if d < obst_margin:
                            total += w_obst * (1.0 / d - 1.0 / obst_margin)
            if w_pair > 0 and n > 1:
                for i in range(n):
                    for j in range(i + 1 if not ordered else 0, n):
                        if i == j:
                            continue
                        px, py = current[i, 0] - current[j, 0], current[i, 1] - current[j, 1]
                        dd = math.sqrt(px * px + py * py)
                        dd = floor if floor > dd else dd
                        if dd < pair_margin:
                            total += w_pair * (1.0 / dd - 1.0 / pair_margin)
        if w_smooth > 0:
            for k in range(horizon - 1):
                for i in range(n):
                    for c in range(2):
                        step = plans[b, k + 1, i, c] - plans[b, k, i, c]
                        if squared:
                            step = step * step
                        total += w_smooth * step
        out[b] = total
    return out


def loop_costs(spec, state, targets, obstacles, plans) -> np.ndarray:
    """J of every plan in ``plans`` (B, H, N, 2) under ``spec`` (a
    :class:`~multinav.expert.cost.CostSpec`), each bit for bit :func:`mpc_cost_loop`'s."""
    model, w = spec.model, spec.weights
    plans = np.ascontiguousarray(plans, dtype=float)
    return _costs(
        np.asarray(state, dtype=float), np.asarray(targets, dtype=float),
        np.asarray(obstacles, dtype=float).reshape(-1, 3), plans, np.tan(plans[..., 1]),
        (float(model.dt), float(model.velocity_decay), float(model.pedal_gain), float(model.wheelbase)),
        (float(w.distance), float(w.heading), float(w.obstacle), float(w.obstacle_margin),
         float(w.vehicle), float(w.vehicle_margin), float(w.smoothness)),
        spec.pair_counting == "ordered", spec.smoothness_form == "squared", 1e-8, 1e-8)
