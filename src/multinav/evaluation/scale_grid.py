"""The scale grid in closed loop: 8 to 50 vehicles, beyond the paper's 6 (``scale@{arch}``).

The grid (:class:`~multinav.params.ScaleParams`, drawn by ``sample_scale``) has two arenas: a
fixed 50 m start square at 8-20 vehicles, and an arena that grows with the count so the density
stays that of the 6-vehicle test layouts, at 10-50 vehicles and 50 vehicles with 25 obstacles.
Each combination runs with the ``evaluate`` block's settings except four: the arena's own step
budget (:func:`~multinav.params.arena_max_steps`), ``scale.scenarios_per_combination`` scenarios,
no step-efficiency rerun (50 single-vehicle reruns per scene would dominate the cost), and
batches small enough that every one of ``evaluate.n_jobs`` workers gets one (a combination is
evaluated alone, and a single batch would run in one process).
"""

from __future__ import annotations

import math

from multinav.data.scenario_sets import scenario_split
from multinav.evaluation.controllers import evaluate_controller
from multinav.evaluation.runner import select_scenarios
from multinav.params import EvaluateParams, ScaleParams, WorldParams
from multinav.threads import worker_count
from multinav.world.combinations import combination_counts


def arena_settings(scale: ScaleParams, evaluate: EvaluateParams) -> dict[str, dict[str, EvaluateParams]]:
    """``{arena: {key: the evaluate settings of that combination}}``."""
    out: dict[str, dict[str, EvaluateParams]] = {}
    per_worker = math.ceil(scale.scenarios_per_combination / worker_count(evaluate.n_jobs))
    for name, arena in scale.arenas().items():
        for key in arena.combinations:
            update = {
                "combinations": [key],
                "scenarios_per_combination": scale.scenarios_per_combination,
                "max_steps": arena.max_steps(combination_counts(key)[0]),
                "step_efficiency": False,
                "batch_size": min(evaluate.batch_size, per_worker),
            }
            out.setdefault(name, {})[key] = evaluate.model_copy(update=update)
    return out


def evaluate_scale(
    name, checkpoint, scale: ScaleParams, evaluate: EvaluateParams, world: WorldParams, rows, *,
    device: str = "cpu", progress=None, filtered: bool = False,
) -> dict[str, dict[str, dict]]:  # fmt: skip
    """``{arena: {v{N}_o{M}: summary}}`` of controller ``name`` on the scale grid's ``rows``; each
    summary has the Table I fields plus ``arena``, ``start_half_width``, ``max_steps`` and
    ``radius`` (``scale.radius``, the graphs' gate; None: each model's own). With ``filtered`` the
    controller drives through ``scale.safety_filter``. A ``ValueError`` names a
    combination with too few scenarios before any episode runs."""
    by_arena: dict[str, list] = {}
    for row in rows:
        by_arena.setdefault(scenario_split(row[0]).removeprefix("scale-"), []).append(row)
    settings = arena_settings(scale, evaluate)
    for arena, combos in settings.items():
        for cfg in combos.values():
            try:
                select_scenarios(by_arena.get(arena, []), cfg.combinations, cfg.scenarios_per_combination)
            except ValueError as err:
                raise ValueError(f"scale grid, arena {arena}: {err} (dvc repro sample_scale)") from None
    safety = scale.safety_filter if filtered else None
    out: dict[str, dict[str, dict]] = {}
    for arena, combos in settings.items():
        geometry = scale.arenas()[arena]
        for key, cfg in combos.items():
            (result,) = evaluate_controller(name, checkpoint, cfg, world, by_arena[arena], device=device,
                                            progress=progress, safety=safety, radius=scale.radius)  # fmt: skip
            width = geometry.half_width(combination_counts(key)[0])
            out.setdefault(arena, {})[key] = {**result.summary, "arena": arena, "start_half_width": width,
                                              "max_steps": cfg.max_steps, "radius": scale.radius}  # fmt: skip
    return out
