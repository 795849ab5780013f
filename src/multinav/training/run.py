"""One training run of one architecture, end to end: data, model, loop, MLflow.

Used by the ``train@{arch}`` stage (pipeline/train.py). MLflow gets one run per training (a resumed
training continues its run; a finished one is left alone) with the flattened ``train`` and ``model`` params, per-epoch
``losses/train``, ``losses/val`` and ``lr``, the best checkpoint and the loss curve as artifacts,
and tags with the git commit and the hashes of the label data.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import torch

from multinav import tracking
from multinav.files import atomic_write
from multinav.params import Params, TrainParams
from multinav.training.dataset import ImitationSet
from multinav.training.loop import EpochHook, TrainState, train_model
from multinav.training.plots import plot_loss_curve
from multinav.training.resume import load_training_checkpoint

EXPERIMENT = "multinav-train"


TRAINING_MODULES = ("multinav.training.run", "multinav.training.imitation_set", "multinav.training.mined")
"""The entry modules of training from labels (with the architecture's own, :func:`training_code`)."""


def training_code(arch: str) -> str:
    """The fingerprint of the code that trains ``arch`` (:func:`multinav.provenance.code_fingerprint`):
    a finished or interrupted training of other code starts afresh."""
    from multinav.models.registry import member_modules
    from multinav.provenance import code_fingerprint

    return code_fingerprint((*TRAINING_MODULES, *member_modules(arch)))


def training_inputs(params: Params, arch: str, labels_dir: str | Path, mined_dir: str | Path | None
                    ) -> tuple[ImitationSet, str, ImitationSet | None]:  # fmt: skip
    """What ``train@{arch}`` trains on: the teacher's set of the labels, its hash, and the mined
    samples of ``mine@{arch}`` when ``mine.enabled`` (their hash joined in)."""
    from multinav.training.imitation_set import teacher_set
    from multinav.training.mined import combined_hash, mined_samples, mined_source

    bounds = (params.world.pedal_max, params.world.steer_max)
    data, data_hash = teacher_set(labels_dir, params.train.seed, params.train.teacher, bounds)
    extra, source = None, mined_source(params.mine, arch)
    if source is not None:
        extra, mined_hash = mined_samples(mined_dir, seed=params.train.seed, teacher=params.train.teacher,
                                          bounds=bounds)
        if not mined_hash:
            raise SystemExit(f"train: mine.enabled, but {mined_dir} holds no rounds (dvc repro mine@{source})")
        data_hash = combined_hash(data_hash, mined_hash)
        print(f"train: {len(extra) if extra else 0} mined samples from {mined_dir}")
    return data, data_hash, extra


def schedule_at_share(cfg: TrainParams) -> TrainParams:
    """The schedule actually run at ``data_fraction`` f: ``max_epochs / f`` epochs (rounded up)
    and both patiences scaled by ``1 / f`` (rounded), so that a learning curve compares shares of
    data at equal optimiser steps, not at equal epochs. f = 1 is unchanged."""
    f = cfg.data_fraction
    if f == 1:
        return cfg
    return cfg.model_copy(
        update={
            "max_epochs": math.ceil(cfg.max_epochs / f),
            "lr_patience": round(cfg.lr_patience / f),
            "early_stop": round(cfg.early_stop / f),
        }
    )


def start_from(model: torch.nn.Module, source: str, arch: str, bounds: tuple[float, float]) -> dict[str, str]:
    """Load the weights ``train.init`` names into ``model`` (fine-tuning); returns what MLflow and
    the checkpoints record of them (the source and its sha256). Raises naming the key if the
    weights are missing, corrupt or of another model."""
    from multinav.models.checkpoint import (
        CheckpointError,
        checkpoint_file,
        load_checkpoint,
        load_original,
        original_path,
        sha256,
    )

    try:
        if source == "original":
            path, weights = original_path(), load_original(bounds=bounds)
        else:
            path = checkpoint_file(source)
            weights, meta = load_checkpoint(path)
            if meta["architecture"] != arch:
                raise CheckpointError(f"{path} holds a {meta['architecture']!r} model, not {arch!r}")
        model.load_state_dict(weights.state_dict())
    except (CheckpointError, ValueError) as err:
        raise SystemExit(f"train.init: {err}") from None
    except RuntimeError as err:  # load_state_dict: other layers or shapes
        raise SystemExit(f"train.init: {source} does not fit {arch} with these model settings: "
                         f"{str(err).splitlines()[0]}") from None
    return {"init": str(source), "init_sha256": sha256(path)}


def write_losses(history: dict[str, list[float]], path: Path) -> None:
    """The loss curves as a DVC plot (dvc.yaml's ``plots``: ``dvc plots diff`` shows two
    experiments' trainings): a row per epoch, ``epoch,train,val,lr``."""
    rows = zip(history["train_loss"], history["val_loss"], history["lr"])
    lines = ["epoch,train,val,lr", *(f"{e},{t:.6g},{v:.6g},{lr:.6g}" for e, (t, v, lr) in enumerate(rows, 1))]
    atomic_write(path, lambda tmp: tmp.write_text("\n".join(lines) + "\n"))


def files_hash(paths: list[Path]) -> str:
    """sha256 over the names and bytes of ``paths`` in sorted order."""
    digest = hashlib.sha256()
    for path in sorted(paths):
        digest.update(path.name.encode())
        with path.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                digest.update(chunk)
    return digest.hexdigest()


def training_split(
    data: ImitationSet, cfg: TrainParams, extra: ImitationSet | None = None
) -> tuple[ImitationSet, ImitationSet, int]:
    """``(training, validation, extra samples)``: ``data`` split (``cfg.split``), the training side
    cut to ``cfg.data_fraction`` of its trajectories, then ``extra`` samples joined to it as
    trajectories of their own; the validation side is that of ``data`` alone."""
    train_set, val_set = data.split(cfg.val_fraction, cfg.seed, by=cfg.split)
    train_set = train_set.keep_trajectories(cfg.data_fraction, cfg.seed)
    if extra is None or not len(extra):
        return train_set, val_set, 0
    offset = int(train_set.trajectory.max()) + 1 if len(train_set) else 0
    extra = dataclasses.replace(extra, trajectory=extra.trajectory + offset)
    return ImitationSet.concatenate([train_set, extra]), val_set, len(extra)


def _mlflow_hooks(mlflow, arch: str, log, run_params: dict, tags: dict) -> tuple[EpochHook, EpochHook]:
    """``(on_start, on_epoch)`` of a training: open (or reopen, on resume) its MLflow run with
    ``run_params`` and ``tags``, then log each epoch's losses and learning rate."""

    def on_start(state: TrainState) -> None:
        if state.finished:  # resumed from a finished run: nothing to train, no run to open
            log(f"{arch}: training had finished at epoch {state.epoch}; MLflow run left as it was")
            return
        if state.mlflow_run_id and tracking.run_exists(mlflow, state.mlflow_run_id):
            mlflow.start_run(run_id=state.mlflow_run_id)
            return
        where = tracking.experiment_tags()
        run = mlflow.start_run(run_name=tracking.run_name(arch, where))
        state.mlflow_run_id = run.info.run_id
        tracking.log_params(mlflow, run_params)
        mlflow.set_tags({"arch": arch, **where, **tags})

    def on_epoch(state: TrainState) -> None:
        last = {"losses/train": "train_loss", "losses/val": "val_loss", "lr": "lr"}
        mlflow.log_metrics({name: state.history[key][-1] for name, key in last.items()}, step=state.epoch)

    return on_start, on_epoch


def _write_records(mlflow, arch: str, state: TrainState, out_dir: Path) -> None:
    """history.json, losses.csv and loss_curve.png of a finished training, and its best weights
    and curve in its MLflow run."""
    best = load_training_checkpoint(out_dir / "best.pt", arch=arch)[1]["extra"]
    (out_dir / "history.json").write_text(
        json.dumps({**state.history, "best_epoch": best["best_epoch"], "best_val_loss": best["val_loss"]})
    )
    write_losses(state.history, out_dir / "losses.csv")
    curve = plot_loss_curve(state.history, f"{arch}: imitation loss", out_dir / "loss_curve.png")
    if mlflow.active_run():
        mlflow.log_metrics({"best/val_loss": best["val_loss"], "best/epoch": best["best_epoch"]})
        mlflow.log_artifact(str(curve))
        mlflow.log_artifact(str(out_dir / "best.pt"), artifact_path="checkpoint")


def run_training(
    arch: str,
    params: Params,
    data: ImitationSet,
    data_hash: str,
    out_dir: str | Path,
    *,
    labels_path: str = "data/labels",
    experiment: str = EXPERIMENT,
    extra: ImitationSet | None = None,
    log=print,
) -> TrainState:
    """Split ``data`` by trajectory, train ``arch`` and track it; writes best.pt, last.pt,
    loss_curve.png and history.json into ``out_dir``.

    ``extra`` samples (collision mining's, :mod:`multinav.mining`) join the training
    side after the split and the data share; the validation split stays that of ``data``."""
    import mlflow

    from multinav.models.registry import build_model

    cfg, model_cfg = schedule_at_share(params.train), params.model_for(arch)
    out_dir = Path(out_dir)
    train_set, val_set, extra_samples = training_split(data, cfg, extra)
    log(f"{arch}: {len(train_set)} training samples from {train_set.n_trajectories} trajectories, "
        f"{len(val_set)} validation samples from {val_set.n_trajectories}"
        + (f" ({extra_samples} of the training samples are extra)" if extra_samples else ""))  # fmt: skip
    torch.manual_seed(cfg.seed)
    bounds = (params.world.pedal_max, params.world.steer_max)
    model = build_model(arch, model_cfg, bounds=bounds)
    init = start_from(model, cfg.init, arch, bounds) if cfg.init else {}
    if init:
        log(f"{arch}: starting from the weights of {cfg.init} (sha256 {init['init_sha256'][:12]})")

    tracking.open_experiment(mlflow, experiment)
    data_params = {"samples_train": len(train_set), "samples_extra": extra_samples, "samples_val": len(val_set),
                   "trajectories_train": train_set.n_trajectories, "trajectories_val": val_set.n_trajectories}
    run_params = {"arch": arch, "train": cfg.model_dump(mode="json"), "model": model_cfg.model_dump(mode="json"),
                  "data": data_params}  # fmt: skip
    tags = {"labels_sha256": data_hash, "labels_dvc_md5": tracking.dvc_out_hash(labels_path),
            "parameters": str(model.num_parameters()), **init}  # fmt: skip
    on_start, on_epoch = _mlflow_hooks(mlflow, arch, log, run_params, tags)
    with tracking.tracked_run_status(mlflow):
        state = train_model(model, train_set, val_set, cfg, out_dir, arch=arch, model_params=model_cfg,
                            data_hash=data_hash, code=training_code(arch), init=init.get("init_sha256", ""),
                            on_start=on_start, on_epoch=on_epoch, log=log)  # fmt: skip
        _write_records(mlflow, arch, state, out_dir)
    return state
