"""The ``scale`` block: the scale grid's arenas, beyond the paper, and the safety filter.
"""

from __future__ import annotations

from typing import Literal

from multinav.params.base import Block, CombinationKey, NonNegFloat, PositiveFloat, PositiveInt
from multinav.params.model import TRAINABLE_ARCHITECTURES
from multinav.params.sample import LayoutParams
from multinav.world.arena import arena_growth, arena_max_steps

CONTROLLER_NAMES = (*TRAINABLE_ARCHITECTURES, "original", "pursuit")
"""Every controller a closed-loop stage runs: the trained ones, the released checkpoint, pursuit."""
ControllerName = Literal[CONTROLLER_NAMES]


class ArenaParams(Block):
    """One arena of the scale grid: the collision-prone placement (starts ``min_separation``
    apart, each target past the starts' centre) with starts in a square of half-width
    ``start_half_width``, targets up to ``target_reach`` past the centre, no scene shift."""

    start_half_width: PositiveFloat
    target_reach: PositiveFloat
    grows_from: PositiveInt | None = None
    """``null``: the same arena at every count. N0: both lengths grow by √(N / N0), which keeps the
    density that N0 vehicles have at the lengths above."""
    combinations: list[CombinationKey]

    def growth(self, vehicles: int) -> float:
        """The factor on both lengths at ``vehicles`` vehicles."""
        return arena_growth(vehicles, self.grows_from)

    def half_width(self, vehicles: int) -> float:
        """The start square's half-width at ``vehicles`` vehicles."""
        return self.start_half_width * self.growth(vehicles)

    def layout(self, base: LayoutParams, vehicles: int) -> LayoutParams:
        """``base`` (the ``sample.layout`` geometry) in this arena at ``vehicles`` vehicles."""
        reach = self.target_reach * self.growth(vehicles)
        return base.model_copy(update={"start_half_width": self.half_width(vehicles), "target_reach": reach,
                                       "scene_shift": 0.0})  # fmt: skip

    def max_steps(self, vehicles: int) -> int:
        """The step budget of an episode here (:func:`arena_max_steps`)."""
        return arena_max_steps(self.half_width(vehicles))


class SafetyFilterParams(Block):
    """A run-time safety filter around the learned policy (:mod:`multinav.evaluation.safety`): a
    deviation beyond the paper; the policy alone is always evaluated too."""

    enabled: bool = False
    """Also evaluate every controller with the filter (``reports/metrics/scale/{arch}_filtered.json``)."""
    horizon: PositiveInt = 5
    """Steps each vehicle's held control is looked ahead."""
    margin: NonNegFloat = 0.0
    """Predicted clearance (m, between circles around the footprints) below which a control is replaced."""
    passes: PositiveInt = 5
    """Rounds of checks, each against the others' controls of the round before (fewer if none changes)."""
    max_speed: PositiveFloat | None = None
    """A speed cap (m/s): each pedal is clipped so that the next speed stays within it (None: none)."""
    goal_horizon: PositiveFloat | None = None
    """The policy behind the filter sees each target at most this far ahead (m), on the straight
    line to it (None: the targets as they are)."""


class ScaleParams(Block):
    """The ``sample_scale`` and ``scale@{arch}`` stages: beyond the paper, 8 to 50 vehicles."""

    controllers: list[ControllerName] = ["agnn", "original"]
    """Which ``scale@{arch}`` stages evaluate (the others write an empty file)."""
    scenarios_per_combination: PositiveInt = 200
    fixed: ArenaParams = ArenaParams(
        start_half_width=25.0, target_reach=20.0, combinations=["v8_o0", "v10_o0", "v12_o0", "v15_o0", "v20_o0"]
    )
    """A 50 m x 50 m start square at every count (the authors' follow-up work)."""
    growing: ArenaParams = ArenaParams(
        start_half_width=15.0, target_reach=20.0, grows_from=6, combinations=["v10_o0", "v20_o0", "v50_o0", "v50_o25"]
    )
    """The density of the 6-vehicle test layouts at every count."""
    radius: PositiveFloat | None = None
    """A distance gate (m) for every model's graph on the grid (None: each model's own ``model.radius``;
    the released checkpoint's is dense)."""
    safety_filter: SafetyFilterParams = SafetyFilterParams()
    """Each controller again with a run-time safety filter (off: the learned policy alone)."""

    def arenas(self) -> dict[str, ArenaParams]:
        return {"fixed": self.fixed, "growing": self.growing}

    def scenario_count(self) -> int:
        """Scenarios (and so episodes per controller) in the whole grid."""
        return self.scenarios_per_combination * sum(len(a.combinations) for a in self.arenas().values())
