"""Arena rules: how many vehicles a layout holds, and an episode's step budget in an arena.
"""

from __future__ import annotations

import math

JAMMING_DENSITY = 0.547
"""Share of the plane that random sequential placement of equal discs covers when no disc fits."""


def vehicle_capacity(start_half_width: float, target_reach: float, min_separation: float) -> int:
    """The most vehicles the collision-prone sampler can place: starts in the ``2w x 2w`` square
    (``w = start_half_width``) and targets within ``target_reach`` of the starts' centre, pairwise
    ``min_separation`` apart, at the density at which random sequential placement of discs jams
    (0.547 of the plane; Feder 1980). The windows widen for stragglers, not to hold crowds: a
    count above this would spin in rejection rounds for minutes."""
    d = min_separation
    disc = math.pi * d * d / 4
    starts = JAMMING_DENSITY * (2 * start_half_width + d) ** 2 / disc
    targets = JAMMING_DENSITY * math.pi * (target_reach + d / 2) ** 2 / disc
    return int(min(starts, targets))


def arena_growth(vehicles: int, grows_from: int | None) -> float:
    """The factor on an arena's lengths at ``vehicles`` vehicles: 1 for a fixed arena
    (``grows_from`` None); else sqrt(N / N0), which keeps the density that N0 vehicles have."""
    return math.sqrt(vehicles / grows_from) if grows_from else 1.0


def arena_max_steps(start_half_width: float) -> int:
    """The step budget of an episode in an arena whose start square has side L = 2 w:
    100 · ⌈1 + L / 30 m⌉. It gives the paper's 200 steps at its 30 m square, 300 at 50 m and 400
    in the 87 m square of 50 vehicles at the test density."""
    return 100 * math.ceil(1 + 2 * start_half_width / 30.0)
