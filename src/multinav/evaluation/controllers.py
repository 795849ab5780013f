"""The controllers the ``evaluate`` stage can run, by name, each with its edge-free variant.

Every registry architecture (:data:`multinav.models.registry.ARCHITECTURES`) plus ``pursuit``,
the analytic :class:`~multinav.evaluation.policies.GoalSeekingPolicy` baseline. For step
efficiency each comes with the same controller run with vehicle-vehicle edges removed (the
paper's lower bound of driving the vehicles one at a time); the pursuit baseline ignores other
vehicles anyway, so it is its own variant.
"""

from __future__ import annotations

from pathlib import Path

from multinav.evaluation.closed_loop import Policy
from multinav.evaluation.policies import GoalSeekingPolicy
from multinav.params import WorldParams
from multinav.world.dynamics import BicycleModel

PURSUIT = "pursuit"


def controller_names() -> tuple[str, ...]:
    from multinav.models.registry import ARCHITECTURES

    return (*ARCHITECTURES, PURSUIT)


def load_controller(
    name: str, checkpoint: str | Path | None, world: WorldParams, device: str = "cpu", radius: float | None = None
) -> tuple[Policy, Policy]:
    """(policy, the same policy without vehicle-vehicle edges) for controller ``name``.

    ``checkpoint`` is required for trained architectures; ``original`` loads the released weights
    (from ``checkpoint`` if given) and ``pursuit`` needs none. ``radius`` gates the graphs the
    model sees at that distance (None: the model's own gate, ``model.radius`` of its training).
    """
    names = controller_names()
    if name not in names:
        raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(names)}")
    if name == PURSUIT:
        policy = GoalSeekingPolicy(model=BicycleModel.from_params(world))
        return policy, policy
    from multinav.models.policy import Policy as ModelPolicy

    if name == "original":
        from multinav.models.checkpoint import load_original

        model = load_original(checkpoint, bounds=(world.pedal_max, world.steer_max))
    else:
        if checkpoint is None:
            raise ValueError(f"controller {name!r} needs a checkpoint")
        from multinav.models.checkpoint import checkpoint_file, load_checkpoint

        model, meta = load_checkpoint(checkpoint_file(checkpoint))
        if meta["architecture"] != name:
            raise ValueError(f"{checkpoint}: holds a {meta['architecture']!r} model, not {name!r}")
    joint = ModelPolicy(model, vehicle_edges=True, radius=radius, device=device)
    alone = ModelPolicy(model, vehicle_edges=False, radius=radius, device=device)
    return joint, alone


def provenance(name: str, checkpoint: str | Path | None) -> dict[str, str]:
    """What an evaluation of ``name`` ran: the sha256 of its weights file and the content hash of
    the labels they were trained on (``none`` where there is no such thing)."""
    from multinav.models.checkpoint import checkpoint_file, load_checkpoint, original_path, sha256

    if name == PURSUIT:
        return {"checkpoint_sha256": "none", "labels_sha256": "none"}
    if name == "original":
        return {"checkpoint_sha256": sha256(checkpoint or original_path()), "labels_sha256": "none"}
    path = checkpoint_file(checkpoint)
    labels = load_checkpoint(path)[1]["extra"].get("data_hash", "unknown")
    return {"checkpoint_sha256": sha256(path), "labels_sha256": str(labels)}


def evaluate_controller(
    name: str,
    checkpoint: str | Path | None,
    evaluate,
    world: WorldParams,
    rows,
    *,
    device: str = "cpu",
    progress=None,
    safety=None,
    radius: float | None = None,
):
    """Controller ``name`` (weights from ``checkpoint``) in closed loop on the test ``rows`` that
    ``evaluate`` (an :class:`~multinav.params.EvaluateParams`) selects: one
    :class:`~multinav.evaluation.runner.CombinationResult` per combination, in key order, yielded
    as each finishes. What the ``evaluate`` stage and ``multinav evaluate`` both run. With
    ``safety`` (a :class:`~multinav.params.SafetyFilterParams`) the controller drives through the
    run-time safety filter (:class:`~multinav.evaluation.safety.SafetyFilter`); ``radius`` as in
    :func:`load_controller`."""
    from multinav.evaluation.runner import evaluate_policy
    from multinav.evaluation.safety import SafetyFilter
    from multinav.world.geometry import Footprint

    policy, independent = load_controller(name, checkpoint, world, device, radius=radius)
    model, footprint = BicycleModel.from_params(world), Footprint.from_params(world)
    if safety is not None:
        policy = SafetyFilter(policy, model, footprint, **safety.model_dump(exclude={"enabled"}))
    alone = independent if evaluate.step_efficiency else None
    return evaluate_policy(policy, rows, evaluate, model, footprint, alone, progress)


def summary_lines(summaries: dict[str, dict]) -> list[str]:
    """One printed line per combination: success, collisions per metre, step efficiency."""
    lines = []
    for key, s in summaries.items():
        rate = "-" if s["collision_rate"] is None else f"{s['collision_rate']:.2e}"
        eff = "-" if s["step_efficiency"] is None else f"{s['step_efficiency']:.3f}"
        lines.append(f"  {key}: success {s['success_to_goal']:.4f}  collisions/m {rate}  step eff {eff}")
    return lines


def log_evaluation(run_name: str, name: str, checkpoint, logged: dict, metrics: dict[str, float], artifact) -> None:
    """One MLflow run in the experiment ``evaluate``: the controller, its provenance, the
    ``logged`` params, ``metrics`` (flat names) and the metrics file ``artifact``."""
    import mlflow

    from multinav import tracking

    tracking.open_experiment(mlflow, "evaluate")
    where = tracking.experiment_tags()
    with mlflow.start_run(run_name=tracking.run_name(run_name, where)):
        mlflow.set_tags({"stage": run_name.split("-")[0], "arch": name, **where, **provenance(name, checkpoint)})
        tracking.log_params(mlflow, {**logged, "arch": name})
        mlflow.log_metrics(metrics)
        mlflow.log_artifact(str(artifact))


def flat_metrics(prefix: str, rows: dict[str, dict]) -> dict[str, float]:
    """``{prefix}/{row}/{field}`` for every number of every row (MLflow metric names)."""
    return {f"{prefix}/{key}/{field}": float(value) for key, row in rows.items() for field, value in row.items()
            if isinstance(value, int | float) and not isinstance(value, bool)}  # fmt: skip
