"""The ``runtime`` block: per-step wall time of the expert and every model.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_validator

from multinav.params.base import Block, NonNegInt, PositiveInt


class RuntimeParams(Block):
    """The ``runtime`` stage: per-step wall time of the expert and of every model, batch 1."""

    scenarios_per_combination: PositiveInt = 3
    """Test scenarios per combination (the first ones of data/scenarios/test.parquet)."""
    steps: Annotated[int, Field(ge=2)] = 30
    """Controller calls per scenario, in closed loop."""
    warmup: NonNegInt = 5
    """Calls per scenario not counted (caches, allocator, first graph)."""
    expert_max_vehicles: NonNegInt = 3
    """The MPC expert is timed only up to this many vehicles (the paper stops at 3)."""
    threads: PositiveInt = 1
    """torch intra-op threads while timing."""

    @model_validator(mode="after")
    def _warmup(self) -> RuntimeParams:
        if self.warmup >= self.steps:
            raise ValueError(f"warmup ({self.warmup}) must be below steps ({self.steps})")
        return self
