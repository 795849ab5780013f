"""The explorer as one self-contained HTML file: chosen scenarios, every controller's episode.

The ``explorer`` stage writes ``reports/explorer.html`` from the report's figure scenarios and its
shipped models: the page of ``multinav explore`` with the episodes built in (playback, controls,
attention, the side-by-side view; editing needs the server).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from multinav.explorer.catalog import Catalog
from multinav.explorer.page import page
from multinav.explorer.playback import play
from multinav.explorer.scenes import Scene


def static_data(catalog: Catalog, set_name: str, scenario_ids: Sequence[str], controllers: Sequence[str]) -> dict:
    """The page's data: the catalog of ``controllers`` on ``scenario_ids`` of set ``set_name``,
    and the episode of each controller on each scenario (:func:`~multinav.explorer.playback.play`)."""
    known = {c.id: c for c in catalog.controllers()}
    missing = [c for c in controllers if c not in known]
    if missing:
        raise ValueError(f"no controller {', '.join(missing)} in this run (have: {', '.join(known)})")
    episodes, groups = {}, {}
    for scenario_id in dict.fromkeys(scenario_ids):
        scenario = catalog.scenario(set_name, scenario_id)
        scene = Scene.of(scenario)
        budget = catalog.max_steps(scenario_id, scenario.n_vehicles)
        runs = {c: play(catalog.load(c), scene, catalog.params, budget) for c in controllers}
        episodes[scenario_id] = {"scene": scene.to_json(), "max_steps": budget, "runs": runs}
        groups.setdefault(scenario.key, []).append(scenario_id)
    world = catalog.params.world
    listed = [{"id": c, "label": known[c].label} for c in controllers]
    return {
        "catalog": {"sets": {set_name: groups}, "controllers": listed, "group": next(iter(groups), None),
                    "first": controllers[0], "second": controllers[1] if len(controllers) > 1 else "",
                    "footprint": {"length": world.vehicle_length, "width": world.vehicle_width}, "filtered": False},
        "episodes": episodes,
    }  # fmt: skip


def write_export(path: str | Path, data: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page(data), encoding="utf-8")
    return path
