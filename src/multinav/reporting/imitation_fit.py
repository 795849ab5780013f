"""How well each model imitates the expert: the validation loss of every trained model beside the
released checkpoint's loss on the same validation samples, and the error by distance to the
nearest vehicle and to the nearest obstacle.

The released weights were trained by the authors on the paper's full 2.5 M samples of their own
expert. A loss on our labels close to our models' says the two experts label the states our expert
visits alike; it does not say how a model fares in the states it drives itself into, which is what
the closed-loop tables measure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from multinav.params import Params
from multinav.reporting.paper import DISPLAY
from multinav.training.dataset import ImitationSet, nearest_obstacle_gap, nearest_vehicle_distance
from multinav.training.imitation_set import vehicle_controls
from multinav.training.loop import evaluate_loss

PROXIMITY_BANDS = ((0.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, np.inf))
"""Distance to the nearest other vehicle, in m; the first band is inside the expert's 5 m vehicle
margin, where its collision term acts."""

OBSTACLE_BANDS = ((0.0, 2.0), (2.0, 4.0), (4.0, 8.0), (8.0, np.inf))
"""Distance from a vehicle's centre to the nearest obstacle's edge, in m (the expert's obstacle
margin is 3 m)."""


def _models(params: Params, models_dir: Path) -> dict[str, torch.nn.Module]:
    """Every trained ``models_dir/{arch}/best.pt`` and ``original``, on the CPU."""
    from multinav.models.checkpoint import load_checkpoint, load_original

    models = {path.parent.name: load_checkpoint(path)[0] for path in sorted(models_dir.glob("*/best.pt"))}
    if models:
        models["original"] = load_original(bounds=(params.world.pedal_max, params.world.steer_max))
    return {arch: model.to(torch.device("cpu")) for arch, model in models.items()}


def control_errors(model: torch.nn.Module, data: ImitationSet, batch_size: int = 4096) -> np.ndarray:
    """(S, N, 2) squared error of ``model``'s controls against the labels; NaN on padding."""
    return (vehicle_controls(model, data, batch_size) - data.controls) ** 2


def interaction_response(model: torch.nn.Module, data: ImitationSet, batch_size: int = 4096) -> np.ndarray:
    """(S, N, 2) how much the other vehicles change each vehicle's control: |u(scene) - u(scene
    without vehicle-vehicle edges)|; 0 for a model that ignores them, NaN on padding."""
    joint = vehicle_controls(model, data, batch_size)
    return np.abs(joint - vehicle_controls(model, data, batch_size, vehicle_edges=False))


def band_means(measures: dict[str, np.ndarray], distance: np.ndarray, bands) -> list[dict]:
    """Per band ``(lo, hi)`` of ``distance`` (S, N; inf excludes a vehicle): the count of vehicles
    and the mean of each (S, N, 2) measure's pedal and steering, as ``{prefix}pedal`` and
    ``{prefix}steer`` for each ``prefix`` key of ``measures`` (None in an empty band)."""
    out = []
    for lo, hi in bands:
        sel = (distance >= lo) & (distance < hi)
        entry = {"band": [lo, hi], "vehicles": int(sel.sum())}
        for prefix, values in measures.items():
            for column, name in enumerate(("pedal", "steer")):
                entry[prefix + name] = float(values[sel, column].mean()) if sel.any() else None
        out.append(entry)
    return out


def proximity_breakdown(params: Params, data: ImitationSet, models_dir: Path) -> dict[str, list[dict]]:
    """Per model and band of :data:`PROXIMITY_BANDS`, on the validation split's vehicles of
    multi-vehicle scenes: the mean squared pedal and steering error (``pedal``, ``steer``) and the
    mean response to the other vehicles (``response_pedal``, ``response_steer``), with the count."""
    _, val_set = data.split(params.train.val_fraction, params.train.seed, by=params.train.split)
    nearest = nearest_vehicle_distance(val_set)
    batch = params.train.batch_size
    return {
        arch: band_means(
            {"": control_errors(model, val_set, batch), "response_": interaction_response(model, val_set, batch)},
            nearest,
            PROXIMITY_BANDS,
        )
        for arch, model in _models(params, models_dir).items()
    }


def obstacle_breakdown(params: Params, data: ImitationSet, models_dir: Path) -> dict[str, list[dict]]:
    """Per model and band of :data:`OBSTACLE_BANDS`, on the validation split's single-vehicle
    scenes with obstacles: the mean squared pedal and steering error by the distance from the
    vehicle's centre to the nearest obstacle's edge. A lone vehicle meets no other vehicle, so the
    near bands are where the expert's obstacle avoidance shows in the labels."""
    _, val_set = data.split(params.train.val_fraction, params.train.seed, by=params.train.split)
    lone = val_set.subset(np.flatnonzero((val_set.vehicle_mask.sum(1) == 1) & val_set.obstacle_mask.any(1)))
    if not len(lone):
        return {}
    gap = nearest_obstacle_gap(lone)
    batch = params.train.batch_size
    return {
        arch: band_means({"": control_errors(model, lone, batch)}, gap, OBSTACLE_BANDS)
        for arch, model in _models(params, models_dir).items()
    }


def proximity_table(breakdown: dict[str, list[dict]], prefix: str = "", nearest: str = "nearest vehicle") -> str:
    """Markdown: ``{prefix}steer / {prefix}pedal`` of :func:`proximity_breakdown` by distance to
    the ``nearest`` (the first column's title), one column per model, the released checkpoint last."""
    archs = sorted(breakdown, key=lambda a: (a == "original", a))
    first = breakdown[archs[0]]

    def band(entry: dict) -> str:
        lo, hi = entry["band"]
        return f"≥ {lo:g} m" if hi == np.inf else f"{lo:g}–{hi:g} m"

    lines = [
        f"| {nearest} | vehicles | " + " | ".join(DISPLAY.get(a, a) for a in archs) + " |",
        "|---|---:|" + "---:|" * len(archs),
    ]
    for i, entry in enumerate(first):
        cells = []
        for arch in archs:
            e = breakdown[arch][i]
            steer, pedal = e[prefix + "steer"], e[prefix + "pedal"]
            cells.append("–" if steer is None else f"{steer:.3f} / {pedal:.3f}")
        lines.append(f"| {band(entry)} | {entry['vehicles']:,} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def validation_losses(params: Params, data: ImitationSet, models_dir: Path) -> dict[str, float]:
    """Loss of the training objective on the validation split of ``data``, per trained model in
    ``models_dir/{arch}/best.pt`` and for ``original``.

    The split, the obstacle headings and the loss are the training stage's own, so a trained
    model's value here is the validation loss recorded in its best checkpoint.
    """
    cfg = params.train
    _, val_set = data.split(cfg.val_fraction, cfg.seed, by=cfg.split)
    cpu = torch.device("cpu")
    return {arch: evaluate_loss(model, val_set, cfg, cpu) for arch, model in _models(params, models_dir).items()}


def training_batches(params: Params, models_dir: Path) -> dict[str, int]:
    """How many training batches each model of :func:`validation_losses` has been through, by
    its BatchNorm layers' own counter (``num_batches_tracked``: one per forward pass in training
    mode, saved with the weights); models without BatchNorm are left out. For the released
    checkpoint this is the one record of how long the authors trained it."""
    counts = {}
    for arch, model in _models(params, models_dir).items():
        tracked = [int(b) for name, b in model.named_buffers() if name.endswith("num_batches_tracked")]
        if tracked:
            counts[arch] = max(tracked)
    return counts


def fit_table(losses: dict[str, float], histories: dict[str, dict], others: dict[str, dict] | None = None,
              batches: dict[str, int] | None = None) -> str:
    """Markdown: validation loss per model, against the released checkpoint, with the epochs run
    and the training batches behind the weights (:func:`training_batches`); ``others``
    ({name: {"losses": {arch: loss}, ...}}, the ``imitation.json`` of committed variants, by
    name) add a column each: the same model's loss in that run, on that run's labels."""
    others = {name: o for name, o in (others or {}).items() if o.get("losses")}
    batches = batches or {}
    reference = losses.get("original")
    head = "| model | validation loss | × released checkpoint's | epochs run | best epoch | training batches |"
    head += "".join(f" {name} (its labels) |" for name in others)
    lines = [head, "|---|---:|---:|---:|---:|---:|" + "---:|" * len(others)]
    for arch, loss in sorted(losses.items(), key=lambda item: item[1]):
        history = histories.get(arch, {})
        ratio = "–" if not reference else f"{loss / reference:.2f}"
        epochs = len(history.get("val_loss", [])) or "–"
        best = history.get("best_epoch", "–")
        count = f"{batches[arch]:,}" if arch in batches else "–"
        cells = "".join(f" {o['losses'][arch]:.4f} |" if arch in o["losses"] else " – |" for o in others.values())
        lines.append(f"| {DISPLAY.get(arch, arch)} | {loss:.4f} | {ratio} | {epochs} | {best} | {count} |{cells}")
    return "\n".join(lines)


def released_across_labels(losses: dict[str, float], solver: str, others: dict[str, dict]) -> str:
    """Markdown: the released checkpoint's validation loss on this run's labels (expert ``solver``)
    beside its loss on the labels of each committed variant whose expert was another solver
    (``others`` as for :func:`fit_table`, each with its ``solver``); empty when there is none.
    A lower loss says the authors' model agrees better with that expert."""
    here = losses.get("original")
    groups: dict[tuple[str, float], list[str]] = {}
    for name, other in others.items():
        theirs, loss = other.get("solver"), other.get("losses", {}).get("original")
        if here is not None and loss is not None and theirs not in (None, solver):
            groups.setdefault((theirs, loss), []).append(name)
    sentences = [
        f"The released checkpoint agrees {'better' if here < loss else 'no better'} with this run's "
        f"`{solver}` labels than with the `{theirs}` labels of {', '.join(names)}: validation loss "
        f"{here:.4f} against {loss:.4f} ({here / loss:.2f}×)."
        for (theirs, loss), names in groups.items()
    ]
    if not sentences:
        return ""
    return " ".join(sentences) + (" Each validation split holds its own expert's trajectories, so the states "
                                  "differ as well as the labels.")
