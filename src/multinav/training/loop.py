"""The imitation training loop (ORIGINAL_IMPLEMENTATION.md section 6).

Loss over a minibatch, with y the expert's first control and y_hat the network output:

    L = mean_{vehicle nodes} sum_c (y_hat_c - y_c)^2  +  w_obs * mean_{obstacle nodes} sum_c y_hat_c^2

(w_obs = 0.1; the obstacle term is dropped for a batch without obstacles). With
``train.proximity_weight`` = k > 0 (a deviation, off by default) the vehicle term of the training
loss is a weighted mean, weight 1 + k for a vehicle with another vehicle closer than
``train.proximity_radius``, 1 otherwise; the validation loss stays unweighted. With
``train.augment`` (a deviation, off by default as in the original) every training minibatch is
moved rigidly scene by scene (:meth:`ImitationSet.augmented`). Adam (lr 0.01, weight
decay 1e-6), ReduceLROnPlateau on the validation loss (factor 0.2, patience 15, floor 1e-8), early
stop after 50 epochs without improvement, at most 500 epochs.

Reproducibility: the weights are initialised under ``torch.manual_seed(seed)`` and the sample
order of epoch e is ``default_rng([seed, e]).permutation``, so a run resumed from its last
checkpoint continues where an uninterrupted run would, and the same seed gives the same
weights on one CPU thread. With 2+ threads on a CPU shared with other work the backward pass is
not bitwise repeatable (the A-GNN's gradients vary by ~1e-7 between identical calls), so such runs
drift apart in the last digits.
"""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from multinav.files import atomic_write
from multinav.models.backbone import GraphController
from multinav.models.checkpoint import SNAPSHOTS
from multinav.models.graph import graph_from_batch
from multinav.params import ModelParams, TrainParams
from multinav.training.dataset import ImitationSet, nearest_vehicle_distance
from multinav.training.resume import load_training_checkpoint, read_run_id, save_training_checkpoint, write_run_id


def pick_device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("train.device is 'cuda' but no CUDA device is available")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def imitation_loss(
    model: torch.nn.Module,
    data: ImitationSet,
    index: np.ndarray,
    obstacle_weight: float,
    device: torch.device,
    proximity: tuple[float, float] | None = None,
) -> tuple[torch.Tensor, int]:
    """The loss of the module docstring on samples ``index``, and its number of vehicle nodes;
    ``proximity`` = (weight k, radius) weights the vehicle term as described there."""
    omask = data.obstacle_mask[index]
    graph = graph_from_batch(
        data.scenes(index), radius=model.radius, obstacle_heading=data.obstacle_heading[index][omask]
    )
    graph = graph.to(device)
    out = model(graph.x, graph.edge_index)
    vmask = data.vehicle_mask[index]
    labels = torch.as_tensor(data.controls[index][vmask], dtype=out.dtype, device=device)
    errors = ((out[graph.is_vehicle] - labels) ** 2).sum(-1)
    if proximity is None:
        loss = errors.mean()
    else:
        weight, radius = proximity
        near = nearest_vehicle_distance(data.subset(index))[vmask] < radius
        w = torch.as_tensor(1.0 + weight * near, dtype=out.dtype, device=device)
        loss = (w * errors).sum() / w.sum()
    obstacle_out = out[~graph.is_vehicle]
    if obstacle_out.numel():
        loss = loss + obstacle_weight * (obstacle_out**2).sum(-1).mean()
    return loss, labels.shape[0]


def adam(model: torch.nn.Module, cfg: TrainParams, fused: bool = True) -> torch.optim.Adam:
    """The training's Adam. ``fused`` updates every tensor in one kernel: the same algorithm, rounded
    otherwise, and as deterministic; on the CPU it saves about a quarter of a batch-64 step, which
    the per-tensor loop spends in Python (``bench/train_throughput.py`` measures both)."""
    return torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=fused)


@torch.no_grad()
def evaluate_loss(
    model: torch.nn.Module, data: ImitationSet, cfg: TrainParams, device: torch.device
) -> float:
    """Validation loss: the per-batch losses averaged with weights = vehicle nodes per batch."""
    model.eval()
    total, weight = 0.0, 0
    for start in range(0, len(data), cfg.batch_size):
        index = np.arange(start, min(start + cfg.batch_size, len(data)))
        loss, n = imitation_loss(model, data, index, cfg.obstacle_weight, device)
        total, weight = total + loss.item() * n, weight + n
    return total / max(weight, 1)


@dataclass
class TrainState:
    """What a checkpoint carries besides the weights and optimiser."""

    epoch: int = 0
    best_val_loss: float = math.inf
    best_epoch: int = 0
    epochs_since_best: int = 0
    finished: bool = False
    history: dict[str, list[float]] = field(
        default_factory=lambda: {"train_loss": [], "val_loss": [], "lr": []}
    )
    mlflow_run_id: str = ""


EpochHook = Callable[[TrainState], None]


RESUMABLE_KEYS = frozenset({"snapshot_every", "max_epochs"})
"""``train`` keys a run resumes across: a snapshot cadence keeps every weight, and a run of N
epochs is the first N epochs of a longer one (each epoch's order comes from the seed and the epoch
alone, the plateau rule never reads the count), so raising ``max_epochs`` trains on, and lowering
it to an epoch already reached ends the run there."""


def _without_resumable(config: dict) -> dict:
    """A checkpoint's train config as far as a resume must match it (:data:`RESUMABLE_KEYS` aside)."""
    return {k: v for k, v in config.items() if k not in RESUMABLE_KEYS}


def _resume(
    model: GraphController, optimizer, scheduler, out_dir: Path, arch: str, model_params: ModelParams,
    identity: dict, cfg: TrainParams, log: Callable[[str], None],
) -> TrainState:
    """The state of the run in ``out_dir/last.pt`` with its weights, optimiser and schedule loaded
    into the given ones, if it is this run (architecture, model params and ``identity``) and has not
    trained past ``cfg.max_epochs``; else a fresh state, with a message naming what differs. Whether
    it is finished is decided afresh under ``cfg``. A corrupt checkpoint is an error."""
    last, best = out_dir / "last.pt", out_dir / "best.pt"
    if not last.exists():
        return TrainState()
    saved, meta = load_training_checkpoint(last, arch=arch)
    extra = meta["extra"]
    theirs = {k: extra.get(k) for k in identity}
    theirs["train_config"] = _without_resumable(theirs["train_config"] or {})
    ours = {**identity, "train_config": _without_resumable(identity["train_config"])}
    stale = [k for k in ours if theirs[k] != ours[k]]
    if meta["model_params"] != model_params:
        stale.insert(0, "model params")
    if extra["epoch"] > cfg.max_epochs:
        stale.append(f"train.max_epochs (it trained {extra['epoch']} epochs, more than {cfg.max_epochs})")
    if best.exists():
        load_training_checkpoint(best, arch=arch)  # a corrupt best.pt stops here, naming the remedy
    elif extra["epoch"] > 0 and not stale:
        stale = ["best.pt missing"]  # the best weights are gone: they cannot be resumed
    if stale:
        log(f"{last}: different {', '.join(stale)}; starting afresh")
        return TrainState()
    model.load_state_dict(saved.state_dict())
    optimizer.load_state_dict(extra["optimizer_state"])
    scheduler.load_state_dict(extra["scheduler_state"])
    log(f"resuming {arch} from {last} at epoch {extra['epoch']}")
    return TrainState(
        epoch=extra["epoch"], best_val_loss=extra["best_val_loss"], best_epoch=extra["best_epoch"],
        epochs_since_best=extra["epochs_since_best"],
        finished=_finished(cfg, extra["epoch"], extra["epochs_since_best"]),
        history={k: list(v) for k, v in extra["history"].items()}, mlflow_run_id=read_run_id(out_dir, extra),
    )  # fmt: skip


def _train_epoch(model: GraphController, train_set: ImitationSet, cfg: TrainParams, epoch: int, optimizer,
                 device: torch.device, proximity: tuple[float, float] | None) -> float:  # fmt: skip
    """One pass over ``train_set`` in epoch ``epoch``'s order (and rigid motions, with
    ``cfg.augment``), both from the seed and the epoch alone, so a resumed run repeats them;
    returns the mean training loss."""
    model.train()
    order = np.random.default_rng([cfg.seed, epoch]).permutation(len(train_set))
    moves = np.random.default_rng([cfg.seed, epoch, 0xA6])
    total, weight = 0.0, 0
    for start in range(0, len(order), cfg.batch_size):
        index = np.sort(order[start : start + cfg.batch_size])
        if len(index) < 2:  # BatchNorm cannot normalise a single sample
            continue
        batch = train_set
        if cfg.augment:  # the rigid motions of epoch e come from their own generator: resumable
            batch, index = train_set.subset(index).augmented(moves), np.arange(len(index))
        loss, n = imitation_loss(model, batch, index, cfg.obstacle_weight, device, proximity)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        total, weight = total + loss.item() * n, weight + n
    return total / max(weight, 1)


def _finished(cfg: TrainParams, epoch: int, epochs_since_best: int) -> bool:
    """Whether a run ends after ``epoch`` epochs: ``cfg.max_epochs`` reached, or no better
    validation loss for ``cfg.early_stop`` epochs."""
    return epoch >= cfg.max_epochs or epochs_since_best >= cfg.early_stop


def _record_epoch(state: TrainState, cfg: TrainParams, train_loss: float, val_loss: float, lr: float) -> bool:
    """Count the epoch into ``state`` (history, best, early stop); returns whether it improved."""
    state.epoch += 1
    state.history["train_loss"].append(train_loss)
    state.history["val_loss"].append(val_loss)
    state.history["lr"].append(lr)
    improved = val_loss < state.best_val_loss
    if improved:
        state.best_val_loss, state.best_epoch, state.epochs_since_best = val_loss, state.epoch, 0
    else:
        state.epochs_since_best += 1
    state.finished = _finished(cfg, state.epoch, state.epochs_since_best)
    return improved


def train_model(
    model: GraphController,
    train_set: ImitationSet,
    val_set: ImitationSet,
    cfg: TrainParams,
    out_dir: str | Path,
    *,
    arch: str,
    model_params: ModelParams,
    data_hash: str,
    code: str = "",
    init: str = "",
    on_epoch: EpochHook | None = None,
    on_start: EpochHook | None = None,
    log: Callable[[str], None] = print,
) -> TrainState:
    """Train ``model`` (freshly initialised under ``cfg.seed``, or holding the starting weights of
    a fine-tuning whose sha256 is ``init``) and write best.pt and last.pt.

    If ``out_dir/last.pt`` belongs to the same architecture, model params, train config, data and
    ``code`` (the training code's fingerprint, :func:`multinav.training.run.training_code`),
    training resumes from it; a checkpoint of another run is set aside with a message, a corrupt
    one is an error. ``on_start`` runs once (after any resume) and ``on_epoch`` after every epoch,
    e.g. for MLflow logging.
    """
    out_dir = Path(out_dir)
    device = pick_device(cfg.device)
    model.to(device)
    optimizer = adam(model, cfg)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimizer, mode="min", factor=cfg.lr_factor, patience=cfg.lr_patience, min_lr=cfg.min_lr
    )
    identity = {"train_config": cfg.model_dump(mode="json"), "data_hash": data_hash, "code": code}
    if init:  # the starting weights of a fine-tuning (their sha256): a resume needs the same
        identity["init_sha256"] = init
    state = _resume(model, optimizer, scheduler, out_dir, arch, model_params, identity, cfg, log)
    if on_start:
        on_start(state)

    def save(path: Path, val_loss: float) -> None:
        extra = {
            **identity, "epoch": state.epoch, "optimizer_state": optimizer.state_dict(),
            "scheduler_state": scheduler.state_dict(), "val_loss": val_loss, "best_val_loss": state.best_val_loss,
            "best_epoch": state.best_epoch, "epochs_since_best": state.epochs_since_best, "history": state.history,
            "finished": state.finished,
        }  # fmt: skip
        save_training_checkpoint(path, model, arch, model_params, extra)
        if state.mlflow_run_id:
            write_run_id(out_dir, state.mlflow_run_id)

    proximity = (cfg.proximity_weight, cfg.proximity_radius) if cfg.proximity_weight else None
    last, best = out_dir / "last.pt", out_dir / "best.pt"
    while not state.finished:
        tic = time.perf_counter()
        train_loss = _train_epoch(model, train_set, cfg, state.epoch, optimizer, device, proximity)
        val_loss = evaluate_loss(model, val_set, cfg, device)
        if not math.isfinite(val_loss) or not math.isfinite(train_loss):
            raise FloatingPointError(f"{arch}: loss became {train_loss} / {val_loss} at epoch {state.epoch + 1}")
        lr = optimizer.param_groups[0]["lr"]
        scheduler.step(val_loss)
        improved = _record_epoch(state, cfg, train_loss, val_loss, lr)
        if cfg.snapshot_every and state.epoch % cfg.snapshot_every == 0:  # before last.pt: a resume redoes it
            save_training_checkpoint(  # the weights alone (no optimiser state): `multinav evaluate` reads it
                out_dir / SNAPSHOTS / f"epoch_{state.epoch:04d}.pt", model, arch, model_params,
                {"epoch": state.epoch, "train_loss": train_loss, "val_loss": val_loss,
                 "samples_train": len(train_set), "data_hash": data_hash})  # fmt: skip
        if improved:  # best first: a run killed in between redoes this epoch on resume
            save(best, val_loss)
            atomic_write(last, lambda tmp: shutil.copyfile(best, tmp))  # same payload
        else:
            save(last, val_loss)
        log(f"{arch} epoch {state.epoch:4d}/{cfg.max_epochs}  train {train_loss:.5f}  val {val_loss:.5f}  "
            f"lr {lr:.1e}  best {state.best_val_loss:.5f} @ {state.best_epoch}  "
            f"{time.perf_counter() - tic:.1f} s")  # fmt: skip
        if on_epoch:
            on_epoch(state)
    return state
