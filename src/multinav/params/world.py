"""The shared ``world`` block: vehicle dynamics and footprint.
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import Field

from multinav.params.base import Block, PositiveFloat


class WorldParams(Block):
    """Vehicle dynamics and footprint (ORIGINAL_IMPLEMENTATION.md section 2)."""

    dt: PositiveFloat = 0.2
    """Simulation step in seconds."""
    velocity_decay: Annotated[float, Field(gt=0, le=1)] = 0.99
    """Per-step speed factor beta in v' = beta v + a dt."""
    pedal_gain: PositiveFloat = 1.0
    wheelbase: PositiveFloat = 2.0
    pedal_max: PositiveFloat = 1.0
    """Pedal bound: a in [-pedal_max, pedal_max]."""
    steer_max: Annotated[float, Field(gt=0, lt=math.pi / 2)] = 0.8
    """Steering bound in radians: delta in [-steer_max, steer_max]."""
    vehicle_length: PositiveFloat = 2.5
    vehicle_width: PositiveFloat = 1.0
