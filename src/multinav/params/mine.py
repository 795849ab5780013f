"""The ``mine`` block: collision mining (a deviation, off by default).
"""

from __future__ import annotations

from typing import Literal

from multinav.params.base import Block, CombinationKey, NonNegInt, PositiveInt, Workers
from multinav.params.expert import LocalExpertParams, Solver
from multinav.params.model import ArchName


class MineExpertParams(Block):
    """Overrides of ``expert`` for the mined labels only (crowds: ``solver: slsqp``, ``scope: local``)."""

    solver: Solver | None = None
    scope: Literal["scene", "local"] | None = None
    local: LocalExpertParams | None = None


class MineParams(Block):
    """The ``mine@{arch}`` stage: collision mining, rounds of DAgger restricted to contacts (a
    deviation, off by default; :mod:`multinav.mining`)."""

    enabled: bool = False
    """``train@{arch}`` also trains on the samples ``mine@{arch}`` found, for the architectures below."""
    architectures: list[ArchName] = ["agnn"]
    """Which architectures mine (``mine@{arch}`` of the others writes nothing)."""
    rounds: PositiveInt = 1
    """Round r mines with the model trained on the labels and rounds 1..r-1."""
    scenarios_per_combination: PositiveInt = 300
    """Fresh scenarios per training combination and round (split ``mine``, the training placement)."""
    steps_before_contact: NonNegInt = 10
    """A new start is the scene this many steps before an episode's first contact."""
    expert_steps: PositiveInt = 40
    """The expert's noise-free run from each new start."""
    combinations: list[CombinationKey] | None = None
    """Which combinations to mine (``v{N}_o{M}``, any counts); default: the training ones."""
    arena: Literal["fixed", "growing"] | None = None
    """``null``: the training layout; ``fixed`` or ``growing``: that scale arena's geometry at each
    count (``scale.fixed``, ``scale.growing``), with its step budget, still the training placement."""
    expert: MineExpertParams = MineExpertParams()
    """Overrides of ``expert`` for the mined labels."""
    n_jobs: Workers = -1
    """Expert worker processes (-1: every CPU)."""
