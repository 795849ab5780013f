"""A trained controller as a label source (``expert.solver: policy``).

The ``label`` stage's rollout (:func:`~multinav.expert.rollout.rollout_expert`) asks its solver for
a plan at every visited state. :class:`PolicySolver` answers with the controller's own control,
a plan of one step: the label a trainer reads (``controls[0]``) is exactly what the controller
applies there, and the rollout around it (noise injection, stop rule, shards, receipts) is the
expert's. The first such controller is the released checkpoint (``expert.policy: original``);
any checkpoint written by ``train@{arch}`` is another (``expert.policy: data/models/agnn``).

Its J is the MPC cost of that one-step plan, and its status is always ``converged``: a forward
pass cannot fail, and its output lies inside the control box by construction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from multinav.expert.cost import CostSpec
from multinav.expert.problem import Problem, Solution, _Base
from multinav.world.batch import SceneBatch

ORIGINAL = "original"


def policy_file(source: str) -> Path:
    """The weights file behind ``expert.policy``: the released checkpoint for ``original``, else
    the checkpoint file (or a training folder's ``best.pt``); raises naming the key."""
    from multinav.models.checkpoint import checkpoint_file, original_path

    if source == ORIGINAL:
        return original_path()
    try:
        return checkpoint_file(source)
    except ValueError as err:
        raise ValueError(f"expert.policy: {err}") from None


def load_policy(source: str, bounds: tuple[float, float]):
    """The controller ``source`` names, as a :class:`~multinav.models.policy.Policy` on the CPU."""
    from multinav.models.checkpoint import load_checkpoint, load_original
    from multinav.models.policy import Policy

    path = policy_file(source)
    model = load_original(path, bounds=bounds) if source == ORIGINAL else load_checkpoint(path)[0]
    return Policy(model)


class PolicySolver(_Base):
    """``solve(problem, warm)``: the controller's control at ``problem.state`` as a one-step plan."""

    name = "policy"

    def __init__(self, spec: CostSpec, lower, upper, source: str):
        super().__init__(spec, lower, upper, 0.0, 0)
        self.source = source
        self.policy = load_policy(source, (float(upper[0]), float(upper[1])))

    def _solve(self, problem: Problem, warm: np.ndarray, previous, started) -> Solution:
        n, m = problem.n_vehicles, problem.n_obstacles
        scene = SceneBatch(problem.state[None], problem.targets[None], np.ones((1, n), bool),
                           problem.obstacles.reshape(1, m, 3), np.ones((1, m), bool))  # fmt: skip
        control = self.policy(scene)[0]
        return self.finish(problem, warm[:1], control[None], "converged", 1, started)


def policy_modules(source: str) -> tuple[str, ...]:
    """The modules whose code turns ``expert.policy``'s weights into controls
    (:mod:`multinav.provenance`; the weights themselves enter the labels' fingerprint by sha256)."""
    from multinav.models.checkpoint import load_checkpoint
    from multinav.models.registry import member_modules

    arch = ORIGINAL if source == ORIGINAL else load_checkpoint(policy_file(source))[1]["architecture"]
    return ("multinav.expert.controller", *member_modules(arch))
