"""The ``evaluate`` block: closed-loop rollouts on the test scenarios.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from multinav.params.base import Block, CombinationKey, PositiveFloat, PositiveInt, Workers


class EvaluateParams(Block):
    """The ``evaluate`` stage: closed-loop rollouts on the test scenarios and their metrics."""

    max_steps: PositiveInt = 200
    stop_window: Annotated[int, Field(ge=2)] = 10
    """An episode ends once every vehicle was still over this many states."""
    stop_tolerance: PositiveFloat = 0.05
    """Still: path length below this and summed heading change below twice this over the window."""
    position_tolerance: PositiveFloat = 1.25
    angle_tolerance: PositiveFloat = 0.2
    batch_size: PositiveInt = 2048
    """Scenes stepped together (one policy call per step for all of them)."""
    combinations: list[CombinationKey] | None = None
    """Which test combinations (``v{N}_o{M}``) to evaluate; default: every one in the test file."""
    scenarios_per_combination: PositiveInt | None = None
    """Take the first K scenarios of each combination; default: all of them."""
    step_efficiency: bool = True
    """Also run each policy with vehicle-vehicle edges removed (doubles the cost)."""
    chunk_scenes: PositiveInt | None = 32
    """Each policy call is split into runs of this many scenes (same controls, faster: the forward's
    per-edge tensors stay in cache); ``None``: one call for the whole batch."""
    n_jobs: Workers = 1
    """Worker processes running batches in parallel (joblib; -1: one per CPU). Same results, same order."""
