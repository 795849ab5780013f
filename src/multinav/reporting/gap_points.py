"""The training-gap study's points: every committed variant of the paper's A-GNN as published, with
what its training consumed (``training.json``), its closed-loop summary and, where its training
kept snapshots, its budget curve; and the committed run's summaries it is read against."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from multinav.params import combination_grid
from multinav.world.combinations import combination_key

BASELINES = ("gain", "transformer", "edgeconv", "mlp")
RELEASED_SAMPLE_PASSES = 66_056 * 4_096
"""The released checkpoint's training budget, at most: its BatchNorm counter (66,056 batches)
times the original's batch of 4,096 (ORIGINAL_IMPLEMENTATION.md section 5.3)."""



@dataclass(frozen=True)
class Snapshot:
    """One evaluated snapshot of a point's training (the ``curve`` stage's entry)."""

    epoch: int
    sample_passes: int
    val_loss: float | None
    success: float
    success_3plus: float | None
    row_success: tuple[tuple[str, float], ...] = ()
    """``success_to_goal`` per evaluated combination, where the curve stage kept it."""

    def success_on(self, rows: tuple[str, ...]) -> float | None:
        """Its mean success over ``rows``; None unless it holds every one of them."""
        return mean_over(dict(self.row_success), rows)


@dataclass(frozen=True)
class Point:
    name: str
    labels: str
    samples: int | None
    scenes: int | None
    keep_every: int
    sample_passes: int | None
    epochs: int | None
    seconds: float | None
    success: float
    success_3plus: float | None
    collisions_per_m: float
    start: str
    per_row: int
    """Test scenarios per combination evaluated."""
    schedule: tuple
    """The ``train`` block but for the targets and the starting weights, as sorted items."""
    curve: tuple[Snapshot, ...] = ()
    """Its evaluated snapshots in epoch order; empty when the training kept none."""
    rows: tuple[str, ...] = ()
    """The test combinations evaluated (``evaluate.combinations``; empty: every one of the test set)."""
    trained_on: tuple[str, ...] = ()
    """The training combinations (``sample.train``)."""
    trajectories: tuple[int, ...] = ()
    """Expert runs per combination of ``trained_on``, in its order (``sample.train``)."""
    row_success: tuple[tuple[str, float], ...] = ()
    """``success_to_goal`` per evaluated combination (its ``metrics/agnn.json``, where kept)."""
    passes_to_best: int | None = None
    """The sample passes up to its best epoch: those its shipped weights (``models/agnn.pt``) hold."""
    batchnorm: dict | None = field(default=None, hash=False, compare=False)
    """Where its labels sit in the released checkpoint's BatchNorm layers (``training.json``'s
    ``labels.batchnorm``, :func:`multinav.reporting.gap_batchnorm.labels_batchnorm`), where recorded."""

    def success_on(self, rows: tuple[str, ...]) -> float | None:
        """Its mean success over ``rows``; None unless it was evaluated on every one of them."""
        return mean_over(dict(self.row_success), rows)

    def runs_on(self, combinations: tuple[str, ...]) -> int | None:
        """Its expert runs (scenes) of ``combinations``; None unless it trained on every one of them."""
        mix = dict(zip(self.trained_on, self.trajectories, strict=True))
        return sum(mix[c] for c in combinations) if mix and set(combinations) <= set(mix) else None

    def share_from(self, combinations: tuple[str, ...]) -> float | None:
        """The share of its training samples drawn from ``combinations`` (every run has the same
        steps); None unless it trained on every one of them."""
        runs = self.runs_on(combinations)
        return None if runs is None else runs / sum(self.trajectories)

    @property
    def partial(self) -> bool:
        """Whether it was evaluated on part of the test rows only: its means compare with others' on
        those rows (:func:`row_references`), not with the all-row means."""
        return bool(self.rows)


@dataclass(frozen=True)
class CommittedRun:
    """What the committed run's A-GNN was trained on and how: its scenes, kept states and schedule."""

    scenes: int
    keep_every: int
    schedule: tuple


def schedule_of(train: dict) -> tuple:
    """The training schedule a point shares with another: the ``train`` block without the targets
    (``teacher``), the starting weights (``init``) and what keeps snapshots."""
    return tuple(sorted((k, v) for k, v in train.items() if k not in ("teacher", "init", "snapshot_every")))


def label_source(params: dict) -> str:
    """The labels in words: who drove the runs and whose controls are the targets."""
    expert = params["expert"]
    if expert["solver"] == "policy":
        who = "released checkpoint" if expert.get("policy", "original") == "original" else f"`{expert['policy']}`"
        source = f"teacher ({who}) rollouts"
    else:
        source = f"`{expert['solver']}` expert"
    if params["train"].get("teacher", "expert") != "expert":
        source += ", released checkpoint's controls as targets"
    return source


def is_published_agnn(params: dict) -> bool:
    """The paper's A-GNN as published: no per-architecture option and no mined samples."""
    return not (params.get("architectures") or {}).get("agnn") and not (params.get("mine") or {}).get("enabled")


def budget_curve(folder: Path) -> tuple[Snapshot, ...]:
    """The A-GNN's evaluated snapshots in a variant's ``metrics/curve/agnn.json``, by epoch."""
    path = Path(folder) / "metrics" / "curve" / "agnn.json"
    if not path.is_file():
        return ()
    entries = json.loads(path.read_text()).values()
    return tuple(sorted((Snapshot(epoch=e["epoch"], sample_passes=e["sample_passes"], val_loss=e.get("val_loss"),
                                  success=e["success"], success_3plus=e.get("success_3plus"),
                                  row_success=tuple(e.get("row_success", {}).items()))
                         for e in entries), key=lambda s: s.epoch))  # fmt: skip


def evaluated_rows(params: dict) -> tuple[str, ...]:
    """The test combinations a variant's ``evaluate.combinations`` keeps, where they are part of its
    test set; empty where it evaluated every one."""
    chosen, test = params["evaluate"].get("combinations"), list(params["sample"]["test"])
    return () if not chosen or set(chosen) >= set(test) else tuple(k for k in test if k in chosen)


def mean_over(success: dict[str, float], rows: tuple[str, ...]) -> float | None:
    """The mean of ``success`` over ``rows``; None unless it holds every one of them."""
    return sum(success[r] for r in rows) / len(rows) if rows and all(r in success for r in rows) else None


def row_success(path: Path) -> tuple[tuple[str, float], ...]:
    """``(combination, success_to_goal)`` of a per-row metrics file; empty without one."""
    if not path.is_file():
        return ()
    return tuple((k, row["success_to_goal"]) for k, row in json.loads(path.read_text()).items())


def starting_weights(params: dict, budget: dict) -> str:
    """Where a point's training started: "scratch", or its ``train.init``; where the training record
    names committed weights equal to those it ran from (``init.same_weights_as``: the run read a copy
    since gone), those."""
    return (budget.get("init") or {}).get("same_weights_as") or params["train"].get("init") or "scratch"


def study_points(variants_dir: Path) -> list[Point]:
    """Every committed variant of the paper's A-GNN as published, by sample passes. A variant with
    a training record (``training.json``, ``multinav variant --models --labels``) gives its samples,
    scenes and budget; one without gives the scenes its params draw, the rest unknown."""
    points = []
    for summary_file in sorted(Path(variants_dir).glob("*/summary/agnn.json")):
        folder = summary_file.parent.parent
        params = yaml.safe_load((folder / "params.yaml").read_text())
        if not is_published_agnn(params):
            continue
        record = folder / "training.json"
        budget = json.loads(record.read_text()) if record.is_file() else {}
        run, labels = budget.get("architectures", {}).get("agnn", {}), budget.get("labels", {})
        summary = json.loads(summary_file.read_text())
        grid = combination_grid(params["sample"]["train"])  # a {v1_o0: count} map, or the list older params hold
        scenes = labels.get("trajectories") or sum(c["scenarios"] for c in grid)
        points.append(Point(
            name=folder.name, labels=label_source(params), samples=labels.get("samples"), scenes=scenes,
            keep_every=params["label"].get("keep_every", 1),
            sample_passes=run.get("sample_passes"), epochs=run.get("epochs"), seconds=run.get("seconds"),
            success=summary["success"], success_3plus=summary["success_3plus"],
            collisions_per_m=summary["collisions_per_m"], start=starting_weights(params, budget),
            per_row=(params["evaluate"].get("scenarios_per_combination")
                     or min(c["scenarios"] for c in combination_grid(params["sample"]["test"]))),
            schedule=schedule_of(params["train"]), curve=budget_curve(folder),
            rows=evaluated_rows(params), trained_on=tuple(combination_key(c["vehicles"], c["obstacles"]) for c in grid),
            trajectories=tuple(c["scenarios"] for c in grid),
            row_success=row_success(folder / "metrics" / "agnn.json"), batchnorm=labels.get("batchnorm"),
            passes_to_best=run.get("samples_train", 0) * run.get("best_epoch", 0) or None,
        ))  # fmt: skip
    return sorted(points, key=lambda p: (p.sample_passes or 0, p.name))


def released_targets(point: Point) -> bool:
    """Whether the point's targets are the released checkpoint's controls (its rollouts or its
    controls at the expert's states)."""
    return "released checkpoint" in point.labels


def teacher_driven(point: Point) -> bool:
    """Whether a controller drove the point's states (``expert.solver: policy``), not the MPC expert."""
    return "rollouts" in point.labels


def references(summary_dir: Path) -> dict[str, dict]:
    """The committed run's summaries of the released checkpoint, its A-GNN and the baselines."""
    found = {}
    for name in ("original", "agnn", *BASELINES):
        path = Path(summary_dir) / f"{name}.json"
        if path.is_file():
            found[name] = json.loads(path.read_text())
    return found


def row_references(metrics_dir: Path, rows: tuple[str, ...]) -> dict[str, float]:
    """The committed run's mean success over ``rows`` alone, per controller of :func:`references`,
    from its per-row metrics (``reports/metrics/{name}.json``)."""
    means = {name: mean_over(dict(row_success(Path(metrics_dir) / f"{name}.json")), rows)
             for name in ("original", "agnn", *BASELINES)}
    return {name: mean for name, mean in means.items() if mean is not None}


def count(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value / 1e6:.2f} M" if value >= 1e6 else f"{value:,.0f}"
