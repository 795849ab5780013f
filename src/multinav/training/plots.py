"""The loss-curve figure of a training run."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot_loss_curve(history: dict[str, list[float]], title: str, path: str | Path) -> Path:
    """Train and validation loss per epoch (log scale) with the learning rate on a second axis."""
    epochs = range(1, len(history["train_loss"]) + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.plot(epochs, history["train_loss"], label="train")
    ax.plot(epochs, history["val_loss"], label="validation")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("imitation loss")
    ax.set_title(title)
    lr_ax = ax.twinx()
    lr_ax.plot(epochs, history["lr"], color="grey", linestyle=":", label="learning rate")
    lr_ax.set_yscale("log")
    lr_ax.set_ylabel("learning rate", color="grey")
    lines = ax.get_lines() + lr_ax.get_lines()
    ax.legend(lines, [line.get_label() for line in lines], loc="upper right")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
