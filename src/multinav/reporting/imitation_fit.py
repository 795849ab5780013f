"""How well each model imitates the expert: the validation loss of every trained model beside the
released checkpoint's loss on the same validation samples.

The released weights were trained by the authors on the paper's full 2.5 M samples of their own
expert. A loss on our labels close to our models' says the two experts label the states our expert
visits alike; it does not say how a model fares in the states it drives itself into, which is what
the closed-loop tables measure.
"""

from __future__ import annotations

from pathlib import Path

import torch

from multinav.config import Params
from multinav.reporting.paper import DISPLAY
from multinav.training.dataset import ImitationSet
from multinav.training.loop import evaluate_loss


def validation_losses(params: Params, data: ImitationSet, models_dir: Path) -> dict[str, float]:
    """Loss of the training objective on the validation split of ``data``, per trained model in
    ``models_dir/{arch}/best.pt`` and for ``original``.

    The split, the obstacle headings and the loss are the training stage's own, so a trained
    model's value here is the validation loss recorded in its best checkpoint.
    """
    from multinav.models.checkpoint import load_checkpoint, load_original

    checkpoints = sorted(models_dir.glob("*/best.pt"))
    if not checkpoints:
        return {}
    cfg = params.train
    _, val_set = data.split(cfg.val_fraction, cfg.seed, by=cfg.split)
    cpu = torch.device("cpu")
    models = {path.parent.name: load_checkpoint(path)[0] for path in checkpoints}
    models["original"] = load_original(bounds=(params.world.pedal_max, params.world.steer_max))
    return {arch: evaluate_loss(model.to(cpu), val_set, cfg, cpu) for arch, model in models.items()}


def fit_table(losses: dict[str, float], histories: dict[str, dict]) -> str:
    """Markdown: validation loss per model, against the released checkpoint, with the epochs run."""
    reference = losses.get("original")
    lines = [
        "| model | validation loss | × released checkpoint's | epochs run | best epoch |",
        "|---|---:|---:|---:|---:|",
    ]
    for arch, loss in sorted(losses.items(), key=lambda item: item[1]):
        history = histories.get(arch, {})
        ratio = "–" if not reference else f"{loss / reference:.2f}"
        epochs = len(history.get("val_loss", [])) or "–"
        best = history.get("best_epoch", "–")
        lines.append(f"| {DISPLAY.get(arch, arch)} | {loss:.4f} | {ratio} | {epochs} | {best} |")
    return "\n".join(lines)
