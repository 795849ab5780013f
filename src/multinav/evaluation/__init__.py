"""Closed-loop evaluation: a batched simulator for any policy, per-episode metrics, summaries.

- :mod:`~multinav.evaluation.closed_loop`: the policy protocol, :func:`rollout`, the stop rule;
- :mod:`~multinav.evaluation.metrics`: success-to-goal, collision onsets and rate, settle steps,
  step and trajectory efficiency;
- :mod:`~multinav.evaluation.runner`: a policy over a scenario table, combination by combination;
- :mod:`~multinav.evaluation.episodes`: the Parquet schema of the episode tables;
- :mod:`~multinav.evaluation.policies`: an analytic goal-seeking baseline.
"""

from multinav.evaluation.closed_loop import Policy, Rollouts, StopRule, rollout
from multinav.evaluation.metrics import EpisodeMetrics, Tolerances, episode_metrics, summarize
from multinav.evaluation.policies import GoalSeekingPolicy
from multinav.evaluation.runner import CombinationResult, evaluate_policy, select_scenarios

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
