"""What a run offers the explorer: its scenario sets and its controllers, each by a stable id.

Scenario sets are the scenario tables of the run (``data/scenarios/test.parquet``, and
``scale.parquet`` where the scale grid was sampled). Controllers, where their weights exist:

- ``original`` (the released checkpoint) and ``pursuit`` (the analytic baseline);
- ``trained/{arch}``: the run's own trainings, ``data/models/{arch}/best.pt``;
- ``shipped/{arch}``: the weights its report ships, ``reports/models/{arch}.pt``;
- ``variant/{name}/{arch}``: a committed variant's, ``reports/variants/{name}/models/{arch}.pt``.

Only ids of this catalog are loaded: the page names no file. Each comes alone or behind the
run-time safety filter of ``scale.safety_filter``, with the evaluator's own
:func:`~multinav.evaluation.controllers.load_controller`.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

from multinav.params import LayoutParams, Params
from multinav.world.combinations import combination_counts
from multinav.world.scenarios import Scenario


class CatalogError(ValueError):
    """An id the catalog does not hold, or weights that do not load."""


@dataclass(frozen=True)
class Controller:
    """``id`` as the page names it; ``name`` for :func:`load_controller`; ``checkpoint`` or None."""

    id: str
    label: str
    name: str
    checkpoint: Path | None = None


@dataclass(frozen=True)
class Loaded:
    """A controller ready to drive: ``policy`` (filtered where asked) and ``model``, the bare
    :class:`~multinav.models.policy.Policy` whose attention the page shows (None for pursuit)."""

    policy: object
    model: object | None

    @property
    def attends(self) -> bool:
        return self.model is not None and self.model.model.supports_attention


def _label(arch: str) -> str:
    from multinav.reporting.paper import DISPLAY

    return DISPLAY.get(arch, arch)


class Catalog:
    """The scenario sets and controllers under ``root`` (a run's checkout), read with ``params``."""

    def __init__(self, root: str | Path, params: Params):
        self.root, self.params = Path(root), params
        self._rows: dict[str, list] = {}
        self._loaded: dict[tuple[str, bool], Loaded] = {}
        self._lock = threading.Lock()

    # scenario sets ------------------------------------------------------------------------------
    def set_paths(self) -> dict[str, Path]:
        found = {name: self.root / "data" / "scenarios" / f"{name}.parquet" for name in ("test", "scale")}
        return {name: path for name, path in found.items() if path.is_file()}

    def rows(self, set_name: str) -> list:
        """``(id, seed, Scenario)`` of set ``set_name``, in file order."""
        from multinav.data.scenario_sets import read_scenarios

        paths = self.set_paths()
        if set_name not in paths:
            have = ", ".join(paths) or "none: run the sample stage"
            raise CatalogError(f"no scenario set {set_name!r} (sets: {have})")
        with self._lock:
            if set_name not in self._rows:
                self._rows[set_name] = read_scenarios(paths[set_name])
            return self._rows[set_name]

    def scenario(self, set_name: str, scenario_id: str) -> Scenario:
        found = next((s for i, _, s in self.rows(set_name) if i == scenario_id), None)
        if found is None:
            raise CatalogError(f"set {set_name!r} holds no scenario {scenario_id!r}")
        return found

    def combinations(self, set_name: str) -> dict[str, list[str]]:
        """Scenario ids per group (``v{N}_o{M}``; in the scale set ``{arena} v{N}_o{M}``), in
        (arena, vehicles, obstacles) order."""
        from multinav.data.scenario_sets import scenario_split

        groups: dict[tuple, list[str]] = {}
        for scenario_id, _, scenario in self.rows(set_name):
            arena = scenario_split(scenario_id).removeprefix("scale-").removeprefix("test")
            order = (arena, *combination_counts(scenario.key))
            groups.setdefault((order, f"{arena} {scenario.key}".strip()), []).append(scenario_id)
        return {label: ids for (_, label), ids in sorted(groups.items())}

    def arena(self, scenario_id: str):
        """The scale arena (:class:`~multinav.params.ArenaParams`) of a scale scenario id, else None."""
        from multinav.data.scenario_sets import scenario_split

        split = scenario_split(scenario_id)
        if not split.startswith("scale-"):
            return None
        arenas = self.params.scale.arenas()
        name = split.removeprefix("scale-")
        if name not in arenas:
            raise CatalogError(f"{scenario_id}: no scale arena {name!r}")
        return arenas[name]

    def layout(self, scenario_id: str | None, vehicles: int) -> LayoutParams:
        """The sampler layout the scene came from (the training layout for an edit of no scene)."""
        base = self.params.sample.layout
        arena = self.arena(scenario_id) if scenario_id else None
        return base if arena is None else arena.layout(base, vehicles)

    def max_steps(self, scenario_id: str | None, vehicles: int) -> int:
        """The evaluator's step budget for the scene: ``evaluate.max_steps``, or the scale arena's."""
        arena = self.arena(scenario_id) if scenario_id else None
        return self.params.evaluate.max_steps if arena is None else arena.max_steps(vehicles)

    # controllers --------------------------------------------------------------------------------
    def controllers(self) -> list[Controller]:
        from multinav.evaluation.controllers import PURSUIT

        found = [Controller("original", "released checkpoint", "original"), Controller(PURSUIT, "pursuit", PURSUIT)]
        for best in sorted((self.root / "data" / "models").glob("*/best.pt")):
            arch = best.parent.name
            found.append(Controller(f"trained/{arch}", f"{_label(arch)} (trained)", arch, best))
        for pt in sorted((self.root / "reports" / "models").glob("*.pt")):
            found.append(Controller(f"shipped/{pt.stem}", f"{_label(pt.stem)} (shipped)", pt.stem, pt))
        for pt in sorted((self.root / "reports" / "variants").glob("*/models/*.pt")):
            variant = pt.parent.parent.name
            found.append(Controller(f"variant/{variant}/{pt.stem}", f"{_label(pt.stem)} ({variant})", pt.stem, pt))
        return found

    def controller(self, controller_id: str) -> Controller:
        found = next((c for c in self.controllers() if c.id == controller_id), None)
        if found is None:
            raise CatalogError(f"no controller {controller_id!r} in this run")
        return found

    def load(self, controller_id: str, safety: bool = False) -> Loaded:
        """The controller ``controller_id``, behind the safety filter where ``safety``; cached."""
        from multinav.evaluation.controllers import PURSUIT, load_controller
        from multinav.evaluation.safety import SafetyFilter
        from multinav.models.checkpoint import CheckpointError
        from multinav.world.dynamics import BicycleModel
        from multinav.world.geometry import Footprint

        key = (controller_id, safety)
        with self._lock:
            if key not in self._loaded:
                c = self.controller(controller_id)
                world = self.params.world
                try:
                    policy, _ = load_controller(c.name, c.checkpoint, world)
                except (CheckpointError, OSError, ValueError) as err:
                    raise CatalogError(f"{controller_id}: {err}") from None
                model = None if c.name == PURSUIT else policy
                if safety:
                    filt = self.params.scale.safety_filter.model_dump(exclude={"enabled"})
                    policy = SafetyFilter(policy, BicycleModel.from_params(world), Footprint.from_params(world), **filt)
                self._loaded[key] = Loaded(policy, model)
            return self._loaded[key]
