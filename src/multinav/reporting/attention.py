"""Attention of the A-GNN over an episode, as dense (receiver, source) matrices."""

from __future__ import annotations

import numpy as np

from multinav.world.batch import SceneBatch


def attention_over_episode(
    policy, states: np.ndarray, targets: np.ndarray, obstacles: np.ndarray
) -> np.ndarray:
    """(T + 1, N, N + M): per state, the mean over graph layers of the pre-softmax logit that
    vehicle i (row) gives to node j (column: vehicles, then obstacles); 0 where there is no edge.

    ``policy`` is a :class:`multinav.models.policy.Policy` of an attention model."""
    t, n = states.shape[:2]
    m = len(obstacles)
    batch = SceneBatch(
        states=states.copy(),
        targets=np.broadcast_to(targets, (t, n, 3)).copy(),
        vehicle_mask=np.ones((t, n), bool),
        obstacles=np.broadcast_to(obstacles.reshape(m, 3), (t, m, 3)).copy(),
        obstacle_mask=np.ones((t, m), bool),
    )
    graph, layers = policy.attention(batch)
    nodes_per_scene = n + m
    out = np.zeros((t, n, nodes_per_scene))
    for layer in layers:
        src, dst = layer.edge_index.numpy()
        scene = graph.batch.numpy()[dst]
        i, j = dst - scene * nodes_per_scene, src - scene * nodes_per_scene
        np.add.at(out, (scene, i, j), layer.logits.numpy())
    return out / max(len(layers), 1)
