"""The ``mine`` block: collision mining (a deviation, off by default).
"""

from __future__ import annotations

from typing import Literal

from pydantic import model_validator

from multinav.params.base import Block, CombinationKey, NonNegInt, PositiveInt, Workers
from multinav.params.expert import LocalExpertParams, Solver
from multinav.params.model import TRAINABLE_ARCHITECTURES, ArchName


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
    samples_from: dict[ArchName, ArchName] = {arch: arch for arch in TRAINABLE_ARCHITECTURES}
    """Whose mined samples ``train@{arch}`` adds, per architecture: its own by default; every
    entry ``agnn`` trains all of them on the A-GNN's rounds (one data set for every model, as the
    paper compares them). dvc.yaml's train stages come from this map, so it names every one."""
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

    @model_validator(mode="after")
    def _every_architecture_has_a_source(self) -> MineParams:
        missing = [arch for arch in TRAINABLE_ARCHITECTURES if arch not in self.samples_from]
        if missing:
            raise ValueError(f"samples_from must name every architecture (dvc.yaml's train stages); missing {missing}")
        return self
