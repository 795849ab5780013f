"""The solve statuses stored with every label, and which of them a trainer uses (meanings:
:mod:`multinav.expert.solvers`). A module of its own, so that reading labels needs no solver."""

STATUSES = ("converged", "acceptable", "iteration_limit", "failed", "error")
"""From best to worst."""
GOOD_STATUSES = frozenset({"converged", "acceptable", "iteration_limit"})
FAILURE_STATUSES = frozenset({"failed", "error"})
