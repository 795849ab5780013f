"""Training checkpoints: a model file of :mod:`multinav.models.checkpoint` (architecture, model
params, bounds, weights) whose ``extra`` carries what resuming needs.

``extra`` keys:

    train_config       the ``train`` params block of the run
    data_hash          content hash of the label shards it was trained on
    epoch              epochs completed
    optimizer_state    Adam state_dict
    scheduler_state    ReduceLROnPlateau state_dict
    val_loss           validation loss after ``epoch``
    best_val_loss      best validation loss so far, and ``best_epoch``
    epochs_since_best  early-stopping counter
    history            per-epoch lists: train_loss, val_loss, lr
    finished           whether training ended (early stop or max epochs)

The MLflow run to continue on resume is kept beside the folder, in ``{folder}.mlflow``
(:func:`run_id_file`), not in the checkpoint: a random run id inside it would give two trainings of
the same params on one machine different bytes.

Any file that :class:`multinav.models.policy.Policy` can load is therefore also what training
writes: ``best.pt`` goes straight into evaluation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from multinav.models.backbone import GraphController
from multinav.models.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from multinav.params import ModelParams

__all__ = ["CheckpointError", "load_training_checkpoint", "save_training_checkpoint"]


def save_training_checkpoint(
    path: str | Path, model: GraphController, arch: str, params: ModelParams, extra: dict[str, Any]
) -> None:
    """Write atomically: a kill during the write never leaves a truncated checkpoint behind."""
    save_checkpoint(path, model, architecture=arch, params=params, extra=extra)


def load_training_checkpoint(
    path: str | Path, arch: str | None = None
) -> tuple[GraphController, dict[str, Any]]:
    """The model and its metadata; with ``arch``, refuse a checkpoint of another architecture."""
    model, meta = load_checkpoint(path)
    if arch is not None and meta["architecture"] != arch:
        raise CheckpointError(
            f"{path}: checkpoint of architecture {meta['architecture']!r}, expected {arch!r}"
        )
    return model, meta


def run_id_file(out_dir: str | Path) -> Path:
    """``{out_dir}.mlflow``: the id of the MLflow run of the training in ``out_dir`` (not a stage
    output: ``data/models/agnn.mlflow`` beside the output ``data/models/agnn``)."""
    out_dir = Path(out_dir)
    return out_dir.with_name(out_dir.name + ".mlflow")


def read_run_id(out_dir: str | Path, extra: dict[str, Any] | None = None) -> str:
    """The MLflow run id recorded for ``out_dir``, or the one a checkpoint of an older release
    carried in its ``extra``, or ``""``."""
    path = run_id_file(out_dir)
    if path.is_file():
        return path.read_text().strip()
    return str((extra or {}).get("mlflow_run_id", ""))


def write_run_id(out_dir: str | Path, run_id: str) -> None:
    path = run_id_file(out_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(run_id + "\n")
