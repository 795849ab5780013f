"""Training checkpoints: the weights plus everything needed to resume or to rebuild the model.

A checkpoint is a plain dict saved with ``torch.save`` and read with
``torch.load(weights_only=True)``: only tensors, numbers, strings, lists and dicts, never pickled
objects. Keys:

    format            "multinav.checkpoint/1"
    arch              registry name of the architecture
    model_config      the keyword arguments that rebuild the model
    train_config      the ``train`` params block of the run
    data_hash         content hash of the label shards it was trained on
    epoch             epochs completed
    model_state       state_dict
    optimizer_state   Adam state_dict
    scheduler_state   ReduceLROnPlateau state_dict
    val_loss          validation loss after ``epoch``
    best_val_loss     best validation loss so far, and ``best_epoch``
    epochs_since_best early-stopping counter
    history           per-epoch lists: train_loss, val_loss, lr
    finished          whether training ended (early stop or max epochs)
    mlflow_run_id     the MLflow run to continue on resume (or "")
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

FORMAT = "multinav.checkpoint/1"
REQUIRED = ("arch", "model_config", "model_state", "epoch")


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or of another architecture."""


def save_checkpoint(payload: dict[str, Any], path: str | Path) -> None:
    """Write atomically: a kill during the write never leaves a truncated checkpoint behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save({"format": FORMAT, **payload}, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, arch: str | None = None) -> dict[str, Any]:
    """Read a checkpoint; with ``arch``, refuse one saved for another architecture."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a damaged or foreign file
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a multinav checkpoint (format {FORMAT!r} expected)")
    missing = [k for k in REQUIRED if k not in payload]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {', '.join(missing)}")
    if arch is not None and payload["arch"] != arch:
        raise CheckpointError(f"{path}: checkpoint of architecture {payload['arch']!r}, expected {arch!r}")
    return payload
