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
    mlflow_run_id      the MLflow run to continue on resume (or "")

Any file that :class:`multinav.models.policy.Policy` can load is therefore also what training
writes: ``best.pt`` goes straight into evaluation.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from multinav.config import ModelParams
from multinav.models.backbone import GraphController
from multinav.models.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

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
