"""The MPC cost of the expert and its analytic gradient (ORIGINAL_IMPLEMENTATION.md section 3.5).

A plan ``u`` (H, N, 2) = [pedal a, steering delta] per step and vehicle is rolled out from the
current states s_0 (N, 4) with the world's bicycle model (explicit Euler, previous-state right-hand
sides), giving s_1..s_H. With p = (x, y) and targets (p*, psi*):

    J =  w_d  sum_{k=1..H} sum_i ||p_ik - p*_i||                               (not squared)
       + w_a  sum_{k=1..H} sum_i |wrap(psi_ik - psi*_i)|
       + w_o  sum_{k=1..H} sum_i sum_o [d_iko < R_o] (1/d_iko - 1/R_o),
                 d_iko = max(||p_ik - c_o|| - r_o, 0) + 1e-8                  (to the obstacle edge)
       + w_c  sum_{k=1..H} sum_{pairs (i, j)} [D_ijk < R_c] (1/D_ijk - 1/R_c),
                 D_ijk = max(||p_ik - p_jk||, 1e-8)                           (centre to centre)
       + w_s  S(u)

Two quirks of the original are named options (:class:`CostSpec`):

- ``smoothness_form``: ``linear`` is the original's *signed* sum of first differences,
  S = sum_{k,i,c} (u_{k+1,i,c} - u_{k,i,c}) = sum_{i,c} (u_{H-1,i,c} - u_{0,i,c}); it is linear
  and biases the first control toward positive pedal and steering. ``squared`` is the intended
  sum of squared first differences.
- ``pair_counting``: ``ordered`` sums over ordered pairs i != j, so each pair counts twice
  (effective weight 2 w_c), as the original does; ``unordered`` counts each pair once.

**Default: the original's form (``linear``, ``ordered``).** The paper's networks were trained on
labels produced by exactly this cost, so reproducing the paper means reproducing its quirks; the
corrected forms are there for deliberate experiments. The 1e-8 floor on D only differs from the
original where two centres coincide (the original divides by zero there).

Vectorised evaluation (no loop over the horizon). With beta the velocity factor, gamma the pedal
gain, L the wheelbase and omega_k = v_k dt tan(delta_k) / L:

    v_k   = beta^k v_0 + gamma dt sum_{j<k} beta^(k-1-j) a_j       (a lower-triangular product)
    psi_k = psi_0 + sum_{j<k} omega_j                               (unwrapped: cos/sin agree)
    x_k   = x_0 + dt sum_{j<k} v_j cos(psi_j),   y_k likewise with sin.

The gradient is the adjoint of these cumulative sums: reverse cumulative sums of the per-step
partial derivatives (see :func:`mpc_cost`). :func:`mpc_cost_loop` is the plain-loop evaluation in
the original's order (one :meth:`BicycleModel.step` per horizon step, Python loops over vehicles,
obstacles and pairs); it is the test reference and what the ``legacy`` solver differentiates.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np

from multinav.params import CostWeights, ExpertParams, WorldParams
from multinav.world.dynamics import BicycleModel, angle_error, wrap_angle

OBSTACLE_EPS = 1e-8
"""Added to the distance to an obstacle's edge, as in the original."""
PAIR_FLOOR = 1e-8
"""Floor on centre-centre distances (the original has none and divides by zero)."""

SmoothnessForm = Literal["linear", "squared"]
PairCounting = Literal["ordered", "unordered"]


@dataclass(frozen=True)
class CostSpec:
    """Everything that defines J apart from the problem data."""

    model: BicycleModel = field(default_factory=BicycleModel.default)
    weights: CostWeights = CostWeights()
    smoothness_form: SmoothnessForm = "linear"
    pair_counting: PairCounting = "ordered"

    @classmethod
    def from_params(cls, expert: ExpertParams, world: WorldParams) -> CostSpec:
        return cls(BicycleModel.from_params(world), expert.weights, expert.smoothness_form, expert.pair_counting)

    def original(self) -> CostSpec:
        """The same weights and physics with the original's quirks switched on."""
        return CostSpec(self.model, self.weights, "linear", "ordered")

    @property
    def pair_multiplier(self) -> float:
        return 2.0 if self.pair_counting == "ordered" else 1.0


@lru_cache(maxsize=64)
def _decay_matrix(horizon: int, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """``powers`` (H,) = beta^k and strictly lower-triangular ``B`` (H, H) = beta^(k-1-j), j < k."""
    k = np.arange(horizon)
    exponent = k[:, None] - 1 - k[None, :]
    lower = np.where(exponent >= 0, beta ** np.maximum(exponent, 0), 0.0)
    powers = beta**k
    powers.flags.writeable = False
    lower.flags.writeable = False
    return powers, lower


def _revcumsum(a: np.ndarray) -> np.ndarray:
    """Reverse cumulative sum along axis 0: out[j] = sum_{k >= j} a[k]."""
    return np.cumsum(a[::-1], axis=0)[::-1]


def check_problem(
    state: np.ndarray, targets: np.ndarray, obstacles: np.ndarray, controls: np.ndarray
) -> None:
    """Raise ``ValueError`` unless the shapes are (N, 4), (N, 3), (M, 3) and (H, N, 2)."""
    n = state.shape[0] if state.ndim == 2 else -1
    if state.ndim != 2 or state.shape[1] != 4 or n < 1:
        raise ValueError(f"states must be (N, 4) with N >= 1, got {state.shape}")
    if targets.shape != (n, 3):
        raise ValueError(f"targets must be ({n}, 3), got {targets.shape}")
    if obstacles.ndim != 2 or obstacles.shape[1] != 3:
        raise ValueError(f"obstacles must be (M, 3), got {obstacles.shape}")
    if controls.ndim != 3 or controls.shape[1:] != (n, 2) or controls.shape[0] < 1:
        raise ValueError(f"controls must be (H, {n}, 2) with H >= 1, got {controls.shape}")


def predicted_states(
    model: BicycleModel, state: np.ndarray, controls: np.ndarray, wrap: bool = True
) -> np.ndarray:
    """States s_1..s_H (H, N, 4) of a plan (H, N, 2), without a horizon loop.

    The heading is wrapped to [-pi, pi) as the model's step does, or with ``wrap=False`` left
    continuous from psi_0.
    """
    x, y, psi, v, _ = _forward(model, state, controls)
    last_v = model.velocity_decay * v[-1] + model.pedal_gain * controls[-1, :, 0] * model.dt
    v_next = np.concatenate([v[1:], last_v[None]], 0)
    return np.stack([x, y, wrap_angle(psi) if wrap else psi, v_next], -1)


def _forward(model: BicycleModel, state: np.ndarray, controls: np.ndarray):
    """x, y, psi at steps 1..H and v, and (cos, sin, tan) at steps 0..H-1; each (H, N)."""
    horizon = controls.shape[0]
    powers, lower = _decay_matrix(horizon, model.velocity_decay)
    dt = model.dt
    pedal, steer = controls[..., 0], controls[..., 1]
    v = powers[:, None] * state[None, :, 3] + (model.pedal_gain * dt) * (lower @ pedal)
    tan = np.tan(steer)
    psi = state[None, :, 2] + np.cumsum(v * (dt / model.wheelbase) * tan, axis=0)
    psi_prev = np.concatenate([state[None, :, 2], psi[:-1]], 0)
    cos, sin = np.cos(psi_prev), np.sin(psi_prev)
    x = state[None, :, 0] + np.cumsum(v * cos * dt, axis=0)
    y = state[None, :, 1] + np.cumsum(v * sin * dt, axis=0)
    return x, y, psi, v, (cos, sin, tan)


def _pair_penalty(px, py, margin: float, scale: float, slope: float, mask, grad: bool):
    """``scale`` sum [D < margin] (1/D - 1/margin) over the offsets (px, py) between vehicles
    (D = max(|p|, PAIR_FLOOR)), where ``mask`` allows; with ``grad`` also the x and y parts of its
    derivative by the first vehicle's position, summed over the last axis, ``slope`` standing for
    ``scale`` (-slope p / D^3 per active pair), else None for both."""
    raw = np.hypot(px, py)
    dd = np.maximum(raw, PAIR_FLOOR)
    active = dd < margin
    if mask is not None:
        active &= mask
    value = scale * np.where(active, 1.0 / dd - 1.0 / margin, 0.0).sum()
    if not grad:
        return value, None, None
    coef = np.where(active & (raw > PAIR_FLOOR), -slope / dd**3, 0.0)
    return value, (coef * px).sum(-1), (coef * py).sum(-1)


def _pair_terms(spec: CostSpec, x: np.ndarray, y: np.ndarray, neighbours: np.ndarray | None) -> list[tuple]:
    """The vehicle-pair penalties of J as ``(offsets, scale, slope, mask)`` for
    :func:`_pair_penalty`: the planned vehicles among themselves, then each against the fixed
    ``neighbours``."""
    w, n = spec.weights, x.shape[1]
    terms = []
    if w.vehicle > 0 and n > 1:
        # the full off-diagonal sum counts each pair twice: halve it for unordered counting; each
        # unordered pair appears twice in the matrix, both times with the same factor
        scale = w.vehicle * spec.pair_multiplier / 2.0
        offsets = (x[..., :, None] - x[..., None, :], y[..., :, None] - y[..., None, :])  # (H, N, N)
        terms.append((offsets, scale, 2.0 * scale, ~np.eye(n, dtype=bool)))
    if neighbours is not None and w.vehicle > 0 and neighbours.shape[1] > 0:
        scale = w.vehicle * spec.pair_multiplier
        offsets = (x[..., None] - neighbours[:, None, :, 0], y[..., None] - neighbours[:, None, :, 1])  # (H, N, K)
        terms.append((offsets, scale, scale, None))
    return terms


def _adjoint(model: BicycleModel, controls: np.ndarray, v: np.ndarray, trig: tuple, gx: np.ndarray,
             gy: np.ndarray, gpsi: np.ndarray) -> np.ndarray:  # fmt: skip
    """dJ/du (H, N, 2) of the state terms, from their partial derivatives g^x_k, g^y_k, g^psi_k
    at steps k = 1..H (the adjoint of the forward cumulative sums). For j = 0..H-1:

        R^x_j = sum_{k>j} g^x_k,  R^y_j likewise
        lambda_k = g^psi_k + dt v_k (-sin psi_k R^x_k + cos psi_k R^y_k)        (k = 1..H)
        R^psi_j = sum_{k>j} lambda_k
        dJ/d delta_j = R^psi_j v_j dt / (L cos^2 delta_j)
        mu_j = dt (cos psi_j R^x_j + sin psi_j R^y_j) + R^psi_j dt tan(delta_j) / L     (= dJ/dv_j)
        dJ/da = gamma dt B^T mu
    """
    cos, sin, tan = trig
    dt, wheelbase = model.dt, model.wheelbase
    rx, ry = _revcumsum(gx), _revcumsum(gy)  # rx[j] = sum over steps k >= j+1 of g^x_k
    lam = gpsi.copy()  # lam[m] is dJ/dpsi_{m+1}, through the cost and through later positions
    lam[:-1] += dt * v[1:] * (-sin[1:] * rx[1:] + cos[1:] * ry[1:])
    rpsi = _revcumsum(lam)
    g = np.empty_like(controls)
    g[..., 1] = rpsi * v * dt / (wheelbase * np.cos(controls[..., 1]) ** 2)
    mu = dt * (cos * rx + sin * ry) + rpsi * dt * tan / wheelbase
    _, lower = _decay_matrix(controls.shape[0], model.velocity_decay)
    g[..., 0] = (model.pedal_gain * dt) * (lower.T @ mu)
    return g


def _smoothness(spec: CostSpec, controls: np.ndarray, g: np.ndarray | None = None) -> float:
    """The smoothness term of J; with ``g``, its derivative is added to ``g`` in place."""
    w = spec.weights.smoothness
    if not (w > 0 and controls.shape[0] > 1):
        return 0.0
    if spec.smoothness_form == "linear":
        if g is not None:
            g[-1] += w
            g[0] -= w
        return w * (controls[-1] - controls[0]).sum()
    diff = np.diff(controls, axis=0)
    if g is not None:
        g[1:] += 2 * w * diff
        g[:-1] -= 2 * w * diff
    return w * (diff**2).sum()


def mpc_cost(
    spec: CostSpec,
    state: np.ndarray,
    targets: np.ndarray,
    obstacles: np.ndarray,
    controls: np.ndarray,
    grad: bool = False,
    neighbours: np.ndarray | None = None,
) -> float | tuple[float, np.ndarray]:
    """J of a plan ``controls`` (H, N, 2) from ``state`` (N, 4); with ``grad`` also dJ/du (H, N, 2)
    (:func:`_adjoint`, plus the smoothness term's own derivative).

    ``targets`` (N, 3) = [x*, y*, psi*], ``obstacles`` (M, 3) = [x, y, r] (M may be 0).

    ``neighbours`` (H, K, 2), optional: the positions at steps 1..H of K more vehicles whose plans
    are held fixed. Each planned vehicle's pair term with each of them is added, with the weight
    that pair has in the whole scene's J (``pair_multiplier`` w_c: under ``ordered`` counting both
    orders involve the planned vehicle). With every other vehicle of a scene as a neighbour, J of
    one vehicle's plan then differs from the whole scene's J by a constant: it is that vehicle's
    block of the scene's problem (:mod:`multinav.expert.local`).

    The kinks (|.| at zero, the hinges at the margins, the norm at the target) take the one-sided
    value numpy's ``sign`` and the indicator give.
    """
    model, w = spec.model, spec.weights
    x, y, psi, v, trig = _forward(model, state, controls)

    dx, dy = x - targets[None, :, 0], y - targets[None, :, 1]
    dist = np.hypot(dx, dy)
    err = wrap_angle(psi - targets[None, :, 2])
    total = w.distance * dist.sum() + w.heading * np.abs(err).sum()
    if grad:
        safe = np.where(dist > 0, dist, 1.0)
        gx = w.distance * dx / safe
        gy = w.distance * dy / safe
        gpsi = w.heading * np.sign(err)

    if w.obstacle > 0 and obstacles.shape[0] > 0:
        ox = x[..., None] - obstacles[None, None, :, 0]
        oy = y[..., None] - obstacles[None, None, :, 1]
        rho = np.hypot(ox, oy)
        outside = rho - obstacles[None, None, :, 2]
        d = np.maximum(outside, 0.0) + OBSTACLE_EPS
        active = d < w.obstacle_margin
        total += w.obstacle * np.where(active, 1.0 / d - 1.0 / w.obstacle_margin, 0.0).sum()
        if grad:
            # d/d rho (1/d) = -1/d^2 where the clip is inactive; zero inside the obstacle.
            coef = np.where(active & (outside > 0), -w.obstacle / d**2 / np.where(rho > 0, rho, 1), 0)
            gx += (coef * ox).sum(-1)
            gy += (coef * oy).sum(-1)

    for (px, py), scale, slope, mask in _pair_terms(spec, x, y, neighbours):
        value, pgx, pgy = _pair_penalty(px, py, w.vehicle_margin, scale, slope, mask, grad)
        total += value
        if grad:
            gx += pgx
            gy += pgy

    if not grad:
        return float(total + _smoothness(spec, controls))
    g = _adjoint(model, controls, v, trig, gx, gy, gpsi)
    return float(total + _smoothness(spec, controls, g)), g


def mpc_cost_loop(
    spec: CostSpec,
    state: np.ndarray,
    targets: np.ndarray,
    obstacles: np.ndarray,
    controls: np.ndarray,
) -> float:
    """J evaluated the original's way: one model step at a time, loops over objects and pairs.

    Independent of :func:`mpc_cost` (it never forms the cumulative sums); same definition. The
    terms are added one at a time in a fixed order (step k; per vehicle: distance, heading, each
    obstacle; then each pair; last the smoothness terms), which
    :func:`multinav.expert.compiled.loop_costs` reproduces bit for bit on a whole batch of plans.
    """
    model, w = spec.model, spec.weights
    horizon, n = controls.shape[0], controls.shape[1]
    total = 0.0
    current = np.asarray(state, dtype=float)
    for k in range(horizon):
        current = model.step(current, controls[k])
        rows = current.tolist()
        for i in range(n):
            xi, yi, psi_i = rows[i][:3]
            total += w.distance * _norm(xi - targets[i, 0], yi - targets[i, 1])
            total += w.heading * angle_error(psi_i, targets[i, 2])
            if w.obstacle > 0:
                for cx, cy, r in obstacles.tolist():
                    d = max(_norm(xi - cx, yi - cy) - r, 0.0) + OBSTACLE_EPS
                    if d < w.obstacle_margin:
                        total += w.obstacle * (1.0 / d - 1.0 / w.obstacle_margin)
        if w.vehicle > 0 and n > 1:
            pairs = (
                itertools.permutations(range(n), 2)
                if spec.pair_counting == "ordered"
                else itertools.combinations(range(n), 2)
            )
            for i, j in pairs:
                dd = max(_norm(rows[i][0] - rows[j][0], rows[i][1] - rows[j][1]), PAIR_FLOOR)
                if dd < w.vehicle_margin:
                    total += w.vehicle * (1.0 / dd - 1.0 / w.vehicle_margin)
    if w.smoothness > 0:
        for k in range(horizon - 1):
            step = controls[k + 1] - controls[k]
            if spec.smoothness_form == "squared":
                step = step * step
            for value in step.ravel():
                total += w.smoothness * value
    return float(total)


def _norm(dx: float, dy: float) -> float:
    """sqrt(dx^2 + dy^2) in plain IEEE operations (not ``hypot``), as the compiled loop has it."""
    return math.sqrt(dx * dx + dy * dy)
