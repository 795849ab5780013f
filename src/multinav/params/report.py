"""The ``report`` block: which episodes the figures show.
"""

from __future__ import annotations

from multinav.params.base import Block, CombinationKey, NonNegInt, PositiveInt


class ReportParams(Block):
    """The ``report`` stage: which episodes the figures show."""

    figure_combination: CombinationKey = "v6_o2"
    """Every model's trajectories and the GIF show this combination's scenario..."""
    figure_index: NonNegInt = 0
    """... number ``figure_index`` (in test-table order)."""
    attention_combination: CombinationKey = "v3_o2"
    attention_index: NonNegInt = 0
    shift_scenarios: NonNegInt = 100
    """Scenes per combination on which the study rolls out each student of the released checkpoint
    beside it, from its training split and from the test set (0: none)."""
    gif_every: PositiveInt = 2
    """Frame stride of the GIF (1 = every simulation step)."""
