"""Closed-loop evaluation: a batched simulator for any policy, per-episode metrics, summaries.

- :mod:`~multinav.evaluation.closed_loop`: the policy protocol and :func:`rollout` (the stop rule
  is :mod:`multinav.world.stopping`'s, shared with the expert);
- :mod:`~multinav.evaluation.metrics`: success-to-goal, collision onsets and rate, settle steps,
  step and trajectory efficiency;
- :mod:`~multinav.evaluation.runner`: a policy over a scenario table, combination by combination;
- :mod:`~multinav.evaluation.episodes`: the Parquet schema of the episode tables;
- :mod:`~multinav.evaluation.policies`: an analytic goal-seeking baseline.
"""

from multinav.evaluation.closed_loop import Policy, Rollouts, rollout
from multinav.evaluation.metrics import EpisodeMetrics, Tolerances, episode_metrics, summarize
from multinav.evaluation.policies import GoalSeekingPolicy
from multinav.evaluation.runner import CombinationResult, evaluate_policy, select_scenarios
from multinav.world.stopping import StopRule

__all__ = [
    "CombinationResult",
    "EpisodeMetrics",
    "GoalSeekingPolicy",
    "Policy",
    "Rollouts",
    "StopRule",
    "Tolerances",
    "episode_metrics",
    "evaluate_policy",
    "rollout",
    "select_scenarios",
    "summarize",
]
