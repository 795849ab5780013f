"""The ``train`` block: imitation training of one architecture.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from multinav.params.base import Block, NonNegFloat, NonNegInt, PositiveFloat, PositiveInt


class TrainParams(Block):
    """Imitation training of one architecture (ORIGINAL_IMPLEMENTATION.md section 6)."""

    seed: NonNegInt = 0
    max_epochs: PositiveInt = 500
    batch_size: PositiveInt = 4096
    """Samples (problems, not nodes) per optimiser step."""
    lr: PositiveFloat = 0.01
    weight_decay: NonNegFloat = 1e-6
    lr_factor: Annotated[float, Field(gt=0, lt=1)] = 0.2
    lr_patience: NonNegInt = 15
    """Epochs without validation improvement before the learning rate drops (paper 15, code 10)."""
    min_lr: NonNegFloat = 1e-8
    early_stop: PositiveInt = 50
    """Epochs without validation improvement before training stops (paper 50, code 15)."""
    obstacle_weight: NonNegFloat = 0.1
    """Weight of the squared obstacle-node outputs in the loss."""
    val_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.2
    """Share of *trajectories* held out for validation (4:1 split)."""
    split: Literal["trajectory", "step"] = "trajectory"
    """``step`` reproduces the original's leaky split of single time steps."""
    proximity_weight: NonNegFloat = 0.0
    """Deviation, off by default: a vehicle's error counts (1 + this) times in the training loss
    while another vehicle is within ``proximity_radius`` (the validation loss stays unweighted)."""
    proximity_radius: PositiveFloat = 10.0
    """Distance in m (vehicle centres) below which ``proximity_weight`` applies."""
    data_fraction: Annotated[float, Field(gt=0, le=1)] = 1.0
    """Share f of the training split's trajectories kept, drawn per (vehicles, obstacles)
    combination; the validation split is unchanged. Below 1 only for learning curves: training
    then runs the same number of optimiser steps as on all the data
    (:func:`multinav.training.run.schedule_at_share`)."""
    augment: bool = False
    """Deviation, off by default (the original has it, switched off): every training minibatch is
    moved rigidly, scene by scene, by a random rotation and shift (the validation set is not)."""
    teacher: Literal["expert", "original"] = "expert"
    """Whose controls are the targets: the MPC expert's labels (the paper), or ``original``, the
    released checkpoint's controls on the same states (the distillation test: a deviation that
    separates the training recipe from the labels)."""
    snapshot_every: NonNegInt = 0
    """Keep the weights of every k-th epoch as ``snapshots/epoch_{e}.pt`` beside best.pt (the
    ``curve`` stage evaluates them in closed loop: success against the optimiser's budget). 0: none.
    It changes no weight, so a training resumes across a change of it."""
    init: str | None = None
    """Fine-tuning (the original's ``pretrained model``): start from these weights instead of a
    fresh initialisation: ``original`` (the released checkpoint, for the paper's A-GNN) or a
    checkpoint file or training folder of the same architecture and model settings. ``null``:
    from scratch."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
