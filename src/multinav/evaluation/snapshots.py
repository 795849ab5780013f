"""Closed-loop success along a training: every snapshot of ``train.snapshot_every``, evaluated.

The ``curve@{arch}`` stage runs each ``data/models/{arch}/snapshots/epoch_{e}.pt`` on the test
scenarios that the ``evaluate`` block selects and writes, per snapshot, its epoch, training
losses, sample passes (epochs x training samples) and the headline metrics
(:func:`~multinav.evaluation.metrics.headline`) and each row's success. The file is rewritten after every snapshot and
kept across runs (``persist``): a snapshot whose weights (sha256) and evaluation settings match
its entry is not evaluated again, so a training that goes on adds only its new points.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from multinav.evaluation.controllers import evaluate_controller
from multinav.evaluation.metrics import headline
from multinav.files import METRIC_DIGITS, write_json
from multinav.models.checkpoint import SNAPSHOTS, load_checkpoint, sha256
from multinav.params import EvaluateParams, WorldParams
from multinav.params.stages import EXECUTION_KEYS

UNREAD = {key.removeprefix("evaluate.") for key in EXECUTION_KEYS if key.startswith("evaluate.")}
"""Evaluation keys that change how the scenes are stepped, not a result."""


def snapshot_files(models_dir: Path) -> list[Path]:
    return sorted((Path(models_dir) / SNAPSHOTS).glob("epoch_*.pt"))


def evaluate_snapshots(
    arch: str, models_dir: Path, evaluate: EvaluateParams, world: WorldParams, rows, out: Path,
    log: Callable[[str], None] = print,
) -> dict[str, dict]:
    """Evaluate every snapshot of ``models_dir`` not yet in ``out`` (see the module docstring);
    returns ``{snapshot name: entry}`` in epoch order."""
    settings = evaluate.model_dump(mode="json", exclude=UNREAD)
    try:
        kept = json.loads(Path(out).read_text()) if Path(out).is_file() else {}
    except json.JSONDecodeError:
        kept = {}  # a file this stage did not finish writing: every snapshot is evaluated afresh
    snapshots = snapshot_files(models_dir)
    result = {k: v for k, v in kept.items() if k in {p.stem for p in snapshots}}
    for path in snapshots:
        digest = sha256(path)
        entry = result.get(path.stem)
        if entry and entry.get("sha256") == digest and entry.get("settings") == settings and "row_success" in entry:
            continue
        extra = load_checkpoint(path)[1]["extra"]
        summaries = {r.key: r.summary for r in evaluate_controller(arch, path, evaluate, world, rows)}
        result[path.stem] = {
            "epoch": extra["epoch"], "train_loss": extra["train_loss"], "val_loss": extra["val_loss"],
            "samples_train": extra["samples_train"], "sample_passes": extra["epoch"] * extra["samples_train"],
            **headline(summaries), "row_success": {key: row["success_to_goal"] for key, row in summaries.items()},
            "sha256": digest, "settings": settings}  # fmt: skip
        log(f"{arch} {path.stem}: success {result[path.stem]['success']:.3f}, val loss {extra['val_loss']:.4f}")
        write_json(out, dict(sorted(result.items())), METRIC_DIGITS)  # after each: a kill loses one snapshot
    write_json(out, dict(sorted(result.items())), METRIC_DIGITS)
    return dict(sorted(result.items()))


def log_curve(arch: str, models_dir: Path, points: dict[str, dict]) -> None:
    """One MLflow run in experiment ``evaluate``, ``curve-{arch}``: every point's success, 3+
    success, collisions per m and losses at its epoch (MLflow's step), for the chart of a metric."""
    import mlflow

    from multinav import tracking

    tracking.open_experiment(mlflow, "evaluate")
    where = tracking.experiment_tags()
    with mlflow.start_run(run_name=tracking.run_name(f"curve-{arch}", where)):
        mlflow.set_tags({"stage": "curve", "arch": arch, **where, "models": str(models_dir)})
        for entry in points.values():
            mlflow.log_metrics({f"curve/{key}": float(entry[key]) for key in
                                ("success", "success_3plus", "collisions_per_m", "train_loss", "val_loss",
                                 "sample_passes") if entry.get(key) is not None}, step=entry["epoch"])  # fmt: skip
