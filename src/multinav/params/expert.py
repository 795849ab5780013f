"""The ``expert`` block: the receding-horizon MPC expert and its solvers.
"""

from __future__ import annotations

from typing import Literal

from pydantic import model_validator

from multinav.params.base import Block, NonNegFloat, PositiveFloat, PositiveInt, ordered

Solver = Literal["slsqp_fd", "slsqp", "legacy", "ipopt", "best", "policy"]


class CostWeights(Block):
    """MPC cost weights and margins (ORIGINAL_IMPLEMENTATION.md section 3.5, training config)."""

    distance: NonNegFloat = 1.0
    heading: NonNegFloat = 0.5
    obstacle: NonNegFloat = 200.0
    obstacle_margin: PositiveFloat = 3.0
    vehicle: NonNegFloat = 200.0
    vehicle_margin: PositiveFloat = 5.0
    smoothness: NonNegFloat = 0.1


class IpoptParams(Block):
    """IPOPT's own stopping rule (solvers ``ipopt`` and ``best``)."""

    tol: PositiveFloat = 1e-6
    """IPOPT's ``tol``: the scaled KKT error at which it stops."""
    max_iter: PositiveInt = 500
    mu_init: PositiveFloat = 0.1
    """Initial barrier parameter."""


IPOPT_SOLVERS = ("ipopt", "best")
SLSQP_SOLVERS = ("slsqp_fd", "slsqp", "legacy", "best")


class LocalExpertParams(Block):
    """The local expert (``expert.scope: local``, :mod:`multinav.expert.local`)."""

    radius: PositiveFloat | None = None
    """``null``: a vehicle's problem holds the pair terms with every vehicle it can meet within the
    horizon (exact); metres: with the vehicles within this distance now (fewer, inexact)."""
    sweeps: PositiveInt = 2
    """Passes over the vehicles per step (a second frees vehicles that one pass leaves stalled:
    ``bench/expert_scaling.py --rollouts``)."""
    update: Literal["gauss_seidel", "jacobi"] = "gauss_seidel"
    """``gauss_seidel``: each vehicle against the others' latest plans (J never rises);
    ``jacobi``: all against the previous pass's plans."""
    group: PositiveInt = 1
    """After each pass, vehicles whose pair terms are active together (up to this many; a larger
    group is left to its vehicles alone) are solved as one block, which frees a crossing that no
    single vehicle can resolve. 1: vehicles alone only."""


class ExpertParams(Block):
    """The receding-horizon MPC expert."""

    horizon: PositiveInt = 20
    solver: Solver = "slsqp_fd"
    policy: str = "original"
    """Solver ``policy``: the controller whose own controls label the visited states (no MPC):
    ``original`` (the released checkpoint) or a checkpoint file or training folder."""
    scope: Literal["scene", "local"] = "scene"
    """``scene``: one problem over every vehicle's plan (the original). ``local`` (a deviation,
    for crowds): each vehicle's own problem against its neighbours' fixed plans, solved by
    ``slsqp``; see ``local``."""
    local: LocalExpertParams = LocalExpertParams()
    weights: CostWeights = CostWeights()
    smoothness_form: Literal["linear", "squared"] = "linear"
    """``linear``: the original's signed sum of first differences; ``squared``: sum of squares."""
    pair_counting: Literal["ordered", "unordered"] = "ordered"
    """``ordered`` counts each vehicle pair twice, as the original does."""
    tol: PositiveFloat = 1e-5
    """SLSQP's ``ftol`` (solvers ``slsqp_fd``, ``slsqp``, ``legacy`` and ``best``'s SLSQP run)."""
    maxiter: PositiveInt = 100
    """SLSQP's iteration limit (the same solvers)."""
    ipopt: IpoptParams = IpoptParams()
    control_lower: tuple[float, float] | None = None
    """Override of the control box; default is the world's [-pedal_max, -steer_max]."""
    control_upper: tuple[float, float] | None = None

    @model_validator(mode="after")
    def _bounds(self) -> ExpertParams:
        if (self.control_lower is None) != (self.control_upper is None):
            raise ValueError("control_lower and control_upper must be given together")
        if self.control_lower is not None:
            for lo, hi, name in zip(self.control_lower, self.control_upper, ("pedal", "steering")):
                ordered(lo, hi, f"{name} bounds")
        return self

    @model_validator(mode="after")
    def _local_solver(self) -> ExpertParams:
        if self.scope == "local" and self.solver != "slsqp":
            raise ValueError(f"scope local solves each vehicle's problem with slsqp (the analytic "
                             f"gradient with fixed neighbours); set solver: slsqp, not {self.solver!r}")
        if not self.policy.strip():
            raise ValueError("policy must name a controller: original or a checkpoint path")
        return self
