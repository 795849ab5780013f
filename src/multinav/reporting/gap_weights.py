"""What a checkpoint's weights record of its training: the training-gap study's footprint table.

Three readings need nothing but the state dict:

* **batches**: the BatchNorm counter (``num_batches_tracked``), the number of training steps;
* **zeroed units**: output rows of a weight matrix whose weights are all below 1e-6 in size. With
  Adam and weight decay added to the gradient (the original's optimiser), a unit whose loss
  gradient vanishes (a ReLU that no longer fires) still gets the decay's gradient, which Adam
  normalises to a full step of the learning rate: its weights run to zero within a few hundred
  steps and stay there;
* **subnormal parameters**: float32 values below the smallest normal number, where such weights
  and their BatchNorm parameters end after many more steps at a decayed learning rate.

The released checkpoint carries much of both; a training that never got there carries none.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

ZERO = 1e-6
"""A unit counts as zeroed when every weight of its row is below this in size."""


@dataclass(frozen=True)
class Footprint:
    batches: int
    units: int
    zeroed_units: int
    parameters: int
    subnormal: int

    @property
    def zeroed_share(self) -> float:
        return self.zeroed_units / self.units if self.units else 0.0

    @property
    def subnormal_share(self) -> float:
        return self.subnormal / self.parameters if self.parameters else 0.0


def state_dict_of(path: str | Path) -> dict[str, torch.Tensor]:
    """The tensors of a plain state dict (the released file) or of this project's model file."""
    saved = torch.load(path, map_location="cpu", weights_only=True)
    return saved["state_dict"] if "state_dict" in saved else saved


def footprint(state: dict[str, torch.Tensor]) -> Footprint:
    """The readings of the module docstring. Parameters are the floating tensors but BatchNorm's
    running statistics; units are the rows of the 2-d weight matrices."""
    matrices = [v for v in state.values() if v.dim() == 2]
    params = [v for k, v in state.items() if v.is_floating_point() and ".running_" not in k]
    tiny = torch.finfo(torch.float32).tiny
    counters = [int(v) for k, v in state.items() if k.endswith("num_batches_tracked")]
    return Footprint(
        batches=max(counters, default=0),
        units=sum(m.shape[0] for m in matrices),
        zeroed_units=sum(int((m.abs().amax(1) < ZERO).sum()) for m in matrices),
        parameters=sum(p.numel() for p in params),
        subnormal=sum(int(((p != 0) & (p.abs() < tiny)).sum()) for p in params),
    )


def footprint_table(rows: dict[str, Footprint]) -> str:
    """Markdown: a line per named checkpoint."""
    lines = ["| weights | training steps (BatchNorm counter) | units with weights decayed to zero | "
             "subnormal parameters |", "|---|---:|---:|---:|"]  # fmt: skip
    for name, f in rows.items():
        lines.append(f"| {name} | {f.batches:,} | {f.zeroed_units:,} of {f.units:,} ({f.zeroed_share:.1%}) | "
                     f"{f.subnormal:,} of {f.parameters:,} ({f.subnormal_share:.1%}) |")
    return "\n".join(lines)


def footprint_finding(released: Footprint, others: dict[str, Footprint]) -> str:
    """The released checkpoint's footprint against the largest of the others, in words."""
    line = (f"The released checkpoint's BatchNorm counter reads {released.batches:,} training steps, and "
            f"{released.zeroed_share:.1%} of its units have weights decayed to zero ({released.subnormal_share:.1%} "
            "of its parameters subnormal): the footprint of Adam's added weight decay acting, step after step, on "
            "units whose loss gradient had vanished.")  # fmt: skip
    if not others:
        return line
    name, most = max(others.items(), key=lambda item: (item[1].zeroed_share, item[1].batches))
    reached = ("none came near the released training's share" if most.zeroed_share < released.zeroed_share / 4
               else "near the released training's share")
    return line + (f" Of the trainings here, the most zeroed is {name}, with {most.zeroed_share:.1%} of its units "
                   f"after {most.batches:,} steps: {reached}.")
