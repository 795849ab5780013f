"""The ``label`` block: the expert's rollouts over the training scenarios and their noise.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, model_validator

from multinav.params.base import Block, NonNegInt, PositiveFloat, PositiveInt, Workers


class NoiseParams(Block):
    """Gaussian state noise of the expert rollouts (ORIGINAL_IMPLEMENTATION.md section 3.7)."""

    enabled: bool = True
    sigma: tuple[float, float, float, float] = (0.25, 0.25, math.pi / 18, 0.25)
    """Standard deviations for [x, y, psi, v]."""
    noise_free_steps: NonNegInt = 10
    base_offsets: tuple[float, float] = (1.0, 1.001)


class LabelParams(Block):
    """The ``label`` stage: closed-loop expert rollouts over the training scenarios."""

    seed: NonNegInt = 0
    steps: PositiveInt = 120
    """Steps per trajectory (paper 120)."""
    noise: NoiseParams = NoiseParams()
    stop_window: PositiveInt = 10
    stop_tolerance: PositiveFloat = 0.05
    position_tolerance: PositiveFloat = 1.0
    angle_tolerance: PositiveFloat = 0.2
    n_jobs: Workers = -1
    """joblib workers; -1 means every core."""
    backend: Literal["joblib", "dask"] = "joblib"
    scheduler_address: str | None = None
    """Dask scheduler address, required when ``backend`` is ``dask``."""
    trajectories_per_shard: PositiveInt = 64
    keep_every: PositiveInt = 1
    """Keep every k-th visited state of each run as a sample (steps 0, k, 2k, ...); the run itself
    is the same. 1: every state (the original)."""
    max_failure_share: float = Field(0.05, ge=0.0, le=1.0)
    """A shard whose share of failed solves (status failed or error) exceeds this stops the
    stage with an error before the shard is written; complete shards stay."""

    @model_validator(mode="after")
    def _backend(self) -> LabelParams:
        if self.backend == "dask" and not self.scheduler_address:
            raise ValueError("backend 'dask' needs scheduler_address")
        return self
