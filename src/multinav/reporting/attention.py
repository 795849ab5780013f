"""Attention of the A-GNN over an episode, as dense (receiver, source) matrices."""

from __future__ import annotations

import numpy as np

from multinav.world.batch import SceneBatch


def attention_layers(policy, states: np.ndarray, targets: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """(T + 1, L, N, N + M): per state and graph layer, the pre-softmax logit that vehicle i (row)
    gives to node j (column: vehicles, then obstacles); 0 where there is no edge.

    ``states`` (T + 1, N, 4) of one scene with ``targets`` (N, 3) and ``obstacles`` (M, 3);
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
    out = np.zeros((t, len(layers), n, nodes_per_scene))
    for k, layer in enumerate(layers):
        src, dst = layer.edge_index.numpy()
        scene = graph.batch.numpy()[dst]
        i, j = dst - scene * nodes_per_scene, src - scene * nodes_per_scene
        np.add.at(out[:, k], (scene, i, j), layer.logits.numpy())
    return out


def attention_over_episode(
    policy, states: np.ndarray, targets: np.ndarray, obstacles: np.ndarray
) -> np.ndarray:
    """(T + 1, N, N + M): the mean over graph layers of :func:`attention_layers` (the paper's
    figure)."""
    layers = attention_layers(policy, states, targets, obstacles)
    return layers.mean(1) if layers.shape[1] else layers.sum(1)
