"""An episode, or one edited state, as the explorer's page shows it.

:func:`play` runs a controller from a scene's states to the end of its episode with the
evaluator's own :func:`~multinav.evaluation.closed_loop.rollout`, step budget and stop rule, and
scores it with :func:`~multinav.evaluation.metrics.episode_metrics`: the same episode, outcome
for outcome, as the ``evaluate`` stage's. :func:`inspect` answers one state: every vehicle's
controls and the attention of each graph layer, through the same
:class:`~multinav.models.policy.Policy`.

Numbers go out rounded to ``DIGITS`` decimals (mm, mrad: under 100 kB per episode of six vehicles, and the
same bytes for the same episode).
"""

from __future__ import annotations

import numpy as np

from multinav.evaluation.closed_loop import rollout
from multinav.evaluation.metrics import Tolerances, collision_flags, episode_metrics
from multinav.explorer.catalog import Loaded
from multinav.explorer.scenes import Scene
from multinav.params import Params
from multinav.reporting.attention import attention_layers
from multinav.world.dynamics import BicycleModel
from multinav.world.geometry import Footprint
from multinav.world.stopping import StopRule

DIGITS = 3


def _round(values: np.ndarray) -> list:
    return np.round(np.asarray(values, dtype=float), DIGITS).tolist()


def _attention(loaded: Loaded, states: np.ndarray, scene: Scene) -> list | None:
    """(T + 1, L, N, N + M) logits of the bare model, or None for a model without attention."""
    if not loaded.attends:
        return None
    return _round(attention_layers(loaded.model, states, scene.targets, scene.obstacles))


def inspect(loaded: Loaded, scene: Scene) -> dict:
    """The controls (N, 2) the controller gives at ``scene``'s states and, for an attention model,
    the logits of each layer (L, N, N + M); ``proposal`` is the bare model's where a filter acts."""
    batch = scene.batch()
    controls = np.asarray(loaded.policy(batch))[0]
    out = {"controls": _round(controls), "proposal": None, "attention": None}
    if loaded.model is not None and loaded.model is not loaded.policy:
        out["proposal"] = _round(loaded.model(batch)[0])
    attention = _attention(loaded, scene.states[None], scene)
    out["attention"] = attention[0] if attention is not None else None
    return out


def play(loaded: Loaded, scene: Scene, params: Params, max_steps: int) -> dict:
    """The closed-loop episode from ``scene``'s states (see the module docstring).

    ``states`` (T + 1, N, 4) and ``controls`` (T, N, 2) as applied; ``contacts[t]`` the vehicles
    in contact (with a vehicle or an obstacle) at state t; per vehicle ``reached``, ``collided``,
    ``success``; ``attention`` per state as :func:`inspect` gives it, or None."""
    world, evaluate = params.world, params.evaluate
    stop = StopRule.from_params(evaluate)
    footprint = Footprint.from_params(world)
    run = rollout(loaded.policy, scene.batch(), BicycleModel.from_params(world), max_steps, stop)
    steps, n = int(run.steps[0]), len(scene.states)
    run = run[:1]
    pair_flags, disc_flags, pair_i, pair_j = collision_flags(run, footprint)
    touching = disc_flags[0].any(-1) if disc_flags.shape[-1] else np.zeros((steps + 1, n), bool)
    touching = touching[: steps + 1].copy()
    for p, (i, j) in enumerate(zip(pair_i, pair_j, strict=True)):
        touching[:, i] |= pair_flags[0, : steps + 1, p]
        touching[:, j] |= pair_flags[0, : steps + 1, p]
    metrics = episode_metrics(run, footprint, Tolerances.from_params(evaluate), stop)
    states = run.states[0, : steps + 1, :n]
    return {
        "steps": steps,
        "stopped": bool(run.stopped[0]),
        "states": _round(states),
        "controls": _round(run.controls[0, :steps, :n]),
        "contacts": [np.flatnonzero(row).tolist() for row in touching],
        "reached": metrics.reached[0, :n].tolist(),
        "collided": metrics.collided[0, :n].tolist(),
        "success": metrics.success[0, :n].tolist(),
        "attention": _attention(loaded, states, scene),
    }
