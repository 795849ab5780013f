"""One closed-loop expert run, as the label stage stores it: the record the expert's rollout
(:mod:`multinav.expert.rollout`) produces and the label shards (:mod:`multinav.data.labels`) hold."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np


@dataclass
class ExpertTrajectory:
    """One closed-loop expert run over S samples."""

    scenario_id: str
    targets: np.ndarray
    """(N, 3)"""
    obstacles: np.ndarray
    """(M, 3)"""
    states: np.ndarray
    """(S, N, 4): the state each plan was computed at."""
    controls: np.ndarray
    """(S, H, N, 2): the whole plan of every sample."""
    status: list[str]
    iterations: np.ndarray
    """(S,) int"""
    cost: np.ndarray
    """(S,) J of each stored plan."""
    seconds: np.ndarray
    """(S,) wall time of each solve (not part of the dataset: it varies run to run)."""
    final_state: np.ndarray
    """(N, 4) the state after the last step."""
    success: bool
    stopped_early: bool
    messages: list[str] = field(default_factory=list)
    stride: int = 1
    """Samples are the states of steps 0, stride, 2 stride, ... (:meth:`every`)."""

    @property
    def n_samples(self) -> int:
        return self.states.shape[0]

    def every(self, k: int) -> ExpertTrajectory:
        """The same run with only the samples of steps 0, k, 2k, ... (``label.keep_every``)."""
        if k == 1:
            return self
        keep = slice(None, None, k)
        return dataclasses.replace(
            self, states=self.states[keep], controls=self.controls[keep], status=self.status[keep],
            iterations=self.iterations[keep], cost=self.cost[keep], seconds=self.seconds[keep],
            stride=self.stride * k)
