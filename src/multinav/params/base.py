"""The schema's foundation: the strict block base, the bounded types and the error it raises.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

PositiveInt = Annotated[int, Field(gt=0)]
NonNegInt = Annotated[int, Field(ge=0)]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


class ConfigError(ValueError):
    """Invalid parameters; the message names every offending key path."""


class Block(BaseModel):
    # allow_inf_nan=False: every float param refuses NaN and infinities ("finite number")
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


def ordered(lo: float, hi: float, name: str) -> None:
    if not lo < hi:
        raise ValueError(f"{name}: lower bound {lo} must be below upper bound {hi}")


class Range(Block):
    """A closed interval ``[low, high]`` with ``low < high``."""

    low: float
    high: float

    @model_validator(mode="after")
    def _check(self) -> Range:
        ordered(self.low, self.high, "range")
        return self


def _positive_or_all(n: int) -> int:
    if n == 0 or n < -1:
        raise ValueError(f"n_jobs must be a positive count or -1 (every CPU), got {n}")
    return n


Workers = Annotated[int, AfterValidator(_positive_or_all)]
"""A count of worker processes, or -1 for one per CPU (:func:`multinav.threads.worker_count`)."""


CombinationKey = Annotated[str, Field(pattern=r"^v[1-9][0-9]*_o[0-9]+$")]
"""A ``v{N}_o{M}`` combination key (:mod:`multinav.world.combinations`)."""
