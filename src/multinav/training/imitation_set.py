"""The imitation set from the label shards (:mod:`multinav.data.labels`).

One sample per stored (trajectory, step): the scene the expert saw and the first control of its
plan. Samples whose solve ``failed`` or raised an ``error`` are left out (their plan is not a
label) and counted; ``iteration_limit`` plans stay in, as in the original. Obstacle nodes get the
random heading feature, drawn from a generator seeded with the training seed.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import torch

from multinav.data.labels import fixed_lists, labels_digest, read_label_table
from multinav.expert.statuses import GOOD_STATUSES
from multinav.models.graph import graph_from_batch
from multinav.training.dataset import ImitationSet, random_obstacle_headings


def imitation_set_from_table(table: pa.Table, seed: int) -> tuple[ImitationSet, dict]:
    """Convert label rows to an :class:`ImitationSet`; returns it and counts of what was left out."""
    ids = table["scenario_id"].to_pylist()
    trajectory_of = {sid: i for i, sid in enumerate(dict.fromkeys(ids))}
    good = pc.is_in(table["status"], value_set=pa.array(sorted(GOOD_STATUSES)))
    dropped = table.num_rows - pc.sum(good).as_py() if table.num_rows else 0
    table = table.filter(good)
    rng = np.random.default_rng([seed, 0x0B57])
    parts = []
    combos = sorted(set(zip(table["n_vehicles"].to_pylist(), table["n_obstacles"].to_pylist())))
    for n, m in combos:
        rows = table.filter(pc.and_(pc.equal(table["n_vehicles"], n), pc.equal(table["n_obstacles"], m)))
        s = rows.num_rows
        controls = pc.list_element(rows["controls"], 0)  # the first step of each plan: (N, 2)
        obstacle_mask = np.ones((s, m), bool)
        parts.append(
            ImitationSet(
                states=fixed_lists(rows["states"], s, (n, 4)),
                targets=fixed_lists(rows["targets"], s, (n, 3)),
                vehicle_mask=np.ones((s, n), bool),
                obstacles=fixed_lists(rows["obstacles"], s, (m, 3)),
                obstacle_mask=obstacle_mask,
                controls=fixed_lists(controls, s, (n, 2)),
                trajectory=np.array([trajectory_of[sid] for sid in rows["scenario_id"].to_pylist()]),
                obstacle_heading=random_obstacle_headings(rng, obstacle_mask),
            )
        )
    if not parts:
        raise ValueError("the label set holds no usable sample (every solve failed?)")
    return ImitationSet.concatenate(parts), {"samples": table.num_rows, "dropped_failed": int(dropped)}


def load_imitation_set(labels_dir: str | Path, seed: int) -> tuple[ImitationSet, str]:
    """The imitation set of a label directory and the hash of its shards."""
    labels_dir = Path(labels_dir)
    data, counts = imitation_set_from_table(read_label_table(labels_dir), seed)
    print(
        f"labels: {counts['samples']} samples from {data.n_trajectories} trajectories"
        f" ({counts['dropped_failed']} failed solves left out)"
    )
    return data, labels_digest(labels_dir)


@torch.no_grad()
def vehicle_controls(
    model: torch.nn.Module, data: ImitationSet, batch_size: int = 4096, *, vehicle_edges: bool = True
) -> np.ndarray:
    """(S, N, 2) controls ``model`` gives every vehicle of ``data``; NaN on padding.
    ``vehicle_edges=False`` removes the vehicle-vehicle edges (each vehicle sees only obstacles)."""
    model.eval()
    out = np.full(data.controls.shape, np.nan)
    for start in range(0, len(data), batch_size):
        index = np.arange(start, min(start + batch_size, len(data)))
        omask = data.obstacle_mask[index]
        graph = graph_from_batch(
            data.scenes(index),
            vehicle_edges=vehicle_edges,
            radius=getattr(model, "radius", None),
            obstacle_heading=data.obstacle_heading[index][omask],
        )
        block = out[index]
        block[data.vehicle_mask[index]] = model(graph.x, graph.edge_index)[graph.is_vehicle].double().numpy()
        out[index] = block
    return out


def teacher_set(
    labels_dir: str | Path, seed: int, teacher: str, bounds: tuple[float, float]
) -> tuple[ImitationSet, str]:
    """What the ``train`` and ``mine`` stages imitate: the labels in ``labels_dir`` with the
    targets of ``teacher`` (:func:`with_teacher`), and its hash: the labels', joined with the
    released weights' sha256 when those give the targets."""
    data, data_hash = load_imitation_set(labels_dir, seed=seed)
    if teacher == "original":
        from multinav.models.checkpoint import original_path, sha256

        data_hash = hashlib.sha256(f"{data_hash}+teacher {sha256(original_path())}".encode()).hexdigest()
    return with_teacher(data, teacher, bounds), data_hash


def with_teacher(data: ImitationSet, teacher: str, bounds: tuple[float, float]) -> ImitationSet:
    """``data`` with the targets of ``teacher`` (``train.teacher``): the expert's labels as they
    are, or ``original``, the released checkpoint's controls on every sample's scene (with the
    sample's own obstacle headings), for the distillation test."""
    if teacher == "expert":
        return data
    if teacher != "original":
        raise ValueError(f"unknown teacher {teacher!r}; choose expert or original")
    from multinav.models.checkpoint import load_original

    controls = vehicle_controls(load_original(bounds=bounds), data)
    print(f"labels: targets are the released checkpoint's controls on {len(data)} samples (distillation)")
    return replace(data, controls=np.where(data.vehicle_mask[..., None], controls, data.controls))
