"""What the released checkpoint's BatchNorm layers remember of its training data, against a label set.

Each BatchNorm layer of the released A-GNN keeps running means and variances of its inputs: the
authors' training samples as the network saw them, layer by layer. Passing a label set's samples
through the same weights (in eval mode, so the running statistics normalise and nothing moves) and
pooling what each layer receives gives the same statistics for our data. Per layer, the median over
its channels of the mean's shift in running standard deviations, ``|mean - running_mean| /
sqrt(running_var)``, and of the variance ratio ``var / running_var`` say whether our data departs
from theirs, and where: the first layer that departs localises a difference of inputs, a later
one a difference of what the layers before made of them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from multinav.models.graph import graph_from_batch

if TYPE_CHECKING:
    from multinav.training.dataset import ImitationSet

SAMPLES = 20_000
"""Label samples drawn (uniformly, seeded) for a label set's statistics: a few million nodes per
layer, so a channel's pooled mean is exact to far below the shifts that matter."""

DEAD_VARIANCE = 1e-6
"""A channel whose running variance is below this saw a constant input in training: a unit whose
weights weight decay drove to zero (the released checkpoint's key layers are mostly such, their
variances subnormal). It says nothing of the data, so it is left out."""


@torch.no_grad()
def batchnorm_shift(model: torch.nn.Module, data: ImitationSet, samples: int = SAMPLES, seed: int = 0,
                    batch_size: int = 2048) -> list[dict]:  # fmt: skip
    """Per BatchNorm layer of ``model`` (module order): its name, channels and live channels
    (:data:`DEAD_VARIANCE`), and over its live channels the median and largest of the mean's shift
    in running standard deviations and the median and range of the variance ratios (none where no
    channel lives), on ``samples`` samples of ``data`` drawn with ``seed`` (all, if fewer)."""
    model.eval()
    layers = {name: m for name, m in model.named_modules() if isinstance(m, torch.nn.BatchNorm1d)}
    if not layers:
        raise ValueError("the model has no BatchNorm layer")
    sums = {name: [0.0, 0.0, 0] for name in layers}  # sum, sum of squares (float64 per channel), rows

    def hook(name):
        def record(_module, inputs, _output):
            x = inputs[0].double()
            acc = sums[name]
            acc[0], acc[1], acc[2] = acc[0] + x.sum(0), acc[1] + (x * x).sum(0), acc[2] + x.shape[0]
        return record

    handles = [m.register_forward_hook(hook(name)) for name, m in layers.items()]
    try:
        rng = np.random.default_rng([seed, 0xB4])
        index = np.sort(rng.choice(len(data), size=min(samples, len(data)), replace=False))
        for start in range(0, len(index), batch_size):
            part = index[start : start + batch_size]
            headings = data.obstacle_heading[part][data.obstacle_mask[part]]
            graph = graph_from_batch(data.scenes(part), radius=getattr(model, "radius", None),
                                     obstacle_heading=headings)
            model(graph.x, graph.edge_index)
    finally:
        for handle in handles:
            handle.remove()
    rows = []
    for name, m in layers.items():
        total, squares, n = sums[name]
        mean = total / n
        var = (squares / n - mean * mean).clamp_min(0.0)
        running_mean, running_var = m.running_mean.double(), m.running_var.double()
        live = (running_var > DEAD_VARIANCE).numpy()
        scale = running_var + m.eps  # what the layer divides by, squared
        shift = ((mean - running_mean).abs() / scale.sqrt()).numpy()[live]
        ratio = (var / scale).numpy()[live]
        row = {"layer": name, "channels": int(m.num_features), "live_channels": int(live.sum())}
        if live.any():
            row.update(median_shift=float(np.median(shift)), max_shift=float(shift.max()),
                       median_ratio=float(np.median(ratio)), min_ratio=float(ratio.min()),
                       max_ratio=float(ratio.max()))  # fmt: skip
        rows.append(row)
    return rows


def labels_batchnorm(labels_dir: str | Path, seed: int, samples: int = SAMPLES) -> dict:
    """:func:`batchnorm_shift` of the released checkpoint on the label set in ``labels_dir`` (its
    obstacle headings drawn with the training ``seed``, as training draws them), with the samples
    used and the variance below which a channel counts as dead."""
    from multinav.models.checkpoint import load_original
    from multinav.training.imitation_set import load_imitation_set

    data, _ = load_imitation_set(labels_dir, seed=seed)
    return {"samples": min(samples, len(data)), "dead_variance": DEAD_VARIANCE,
            "layers": batchnorm_shift(load_original(), data, samples, seed)}

