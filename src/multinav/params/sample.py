"""The ``sample`` block: the training and test grids and the samplers' geometry.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, model_validator

from multinav.params.base import Block, NonNegFloat, NonNegInt, PositiveFloat, PositiveInt, Range
from multinav.world.arena import vehicle_capacity
from multinav.world.combinations import combination_counts, combination_key


def combination_grid(value: Any) -> Any:
    """A grid as params spell it, ``{v1_o0: 100, v2_o1: 60, ...}`` (one short params key per
    combination, so ``dvc params diff`` and ``-S sample.train.v1_o0=200`` name single counts), as
    the list of ``{vehicles, obstacles, scenarios}`` the schema holds; a list passes unchanged."""
    if not isinstance(value, dict):
        return value
    grid = []
    for key, scenarios in value.items():
        vehicles, obstacles = combination_counts(str(key))
        if isinstance(scenarios, bool) or not isinstance(scenarios, int) or scenarios < 1:
            raise ValueError(f"{key}: a scenario count must be a positive integer, got {scenarios!r}")
        grid.append({"vehicles": vehicles, "obstacles": obstacles, "scenarios": scenarios})
    return grid


class Combination(Block):
    """A (vehicles, obstacles) combination and how many scenarios to draw for it."""

    vehicles: PositiveInt
    obstacles: NonNegInt
    scenarios: PositiveInt

    @property
    def key(self) -> str:
        return combination_key(self.vehicles, self.obstacles)


Grid = Annotated[list[Combination], BeforeValidator(combination_grid)]
"""Scenario counts per combination: ``{v{N}_o{M}: count}`` in params (:func:`combination_grid`)."""


class LayoutParams(Block):
    """Geometry of the scenario samplers (ORIGINAL_IMPLEMENTATION.md section 4)."""

    start_half_width: PositiveFloat = 15.0
    """Collision sampler: starts ~ U([-w, w]^2)."""
    target_reach: PositiveFloat = 20.0
    """Collision sampler: targets lie up to this far past the centre of the starts."""
    target_lateral_sigma: NonNegFloat = 3.0
    scene_shift: NonNegFloat = 10.0
    """The whole scene is shifted by U([-s, s]^2)."""
    normal_half_width: PositiveFloat = 25.0
    """Independent sampler: starts and targets ~ U([-w, w]^2)."""
    min_separation: PositiveFloat = 5.0
    """Minimum pairwise distance between starts and between targets (m)."""
    obstacle_clearance: PositiveFloat = 5.0
    """Minimum gap between an obstacle's edge and every start and target centre (m)."""
    obstacle_radius: Range = Range(low=1.0, high=3.0)
    obstacle_lateral: PositiveFloat = 7.0
    """Obstacles lie up to this far beside the straight start-target route."""
    obstacle_longitudinal_margin: NonNegFloat = 7.0
    """... and from this far before the start to this far past the target."""
    widen_every: PositiveInt = 100
    """Rejection rounds per metre of widening (the original widens by floor(3 f / 100))."""
    widen_step: NonNegFloat = 3.0
    obstacle_widening: Literal["batch", "scenario"] = "batch"
    """How the test obstacles' search window widens. ``batch`` (the original): f counts the
    rounds in which a whole batch of ``widening_batch`` problems did not reduce its number of
    invalid candidates, emulated per scenario with the counter of a fixed reference batch (up to
    6 vehicles); ``scenario``: f counts every round of the scenario itself (wider, earlier)."""
    widening_batch: PositiveInt = 4000
    """Problems in the reference batch of ``batch`` widening (the original's 4000 per row).
    Scenes with more than 6 vehicles (beyond the original's grid) widen per scenario."""
    repair_after: PositiveInt | None = 100
    """Failed whole-layout rounds after which only the vehicles that violate the separation are
    redrawn (so crowded scenes can be drawn); null keeps the original's pure rejection."""

    def vehicle_capacity(self) -> int:
        """The most vehicles this layout's collision-prone sampler can place
        (:func:`multinav.world.arena.vehicle_capacity`)."""
        return vehicle_capacity(self.start_half_width, self.target_reach, self.min_separation)


class SampleParams(Block):
    """The ``sample`` stage: training and test scenario layouts."""

    seed: NonNegInt = 0
    collision_mode: bool = True
    """Multi-vehicle scenes use the collision-prone sampler (paper default)."""
    train: Grid
    """The training mix (the paper's 11 combinations of section 3.9)."""
    test: Grid
    """The test grid (the paper's 25 combinations, up to 6 vehicles)."""
    layout: LayoutParams = LayoutParams()

    @model_validator(mode="after")
    def _unique_and_feasible(self) -> SampleParams:
        capacity = self.layout.vehicle_capacity()
        for split in ("train", "test"):
            keys = [c.key for c in getattr(self, split)]
            dup = sorted({k for k in keys if keys.count(k) > 1})
            if dup:
                raise ValueError(f"{split}: combination listed twice: {', '.join(dup)}")
            crowded = [c.key for c in getattr(self, split) if self.collision_mode and c.vehicles > capacity]
            if crowded:
                raise ValueError(
                    f"{split}: {', '.join(crowded)}: at most {capacity} vehicles fit the layout "
                    f"(starts within {self.layout.start_half_width:g} m, targets within "
                    f"{self.layout.target_reach:g} m, {self.layout.min_separation:g} m apart); "
                    "raise layout.start_half_width and layout.target_reach or lower the count"
                )
        return self
