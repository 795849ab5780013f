"""Scene graphs: node features, node types and edge indices for a batch of scenes.

Every scene contributes its vehicles, then its obstacles, as nodes (ORIGINAL_IMPLEMENTATION.md
section 5.1). Node features are 8-dimensional::

    vehicle   [x, y, theta, v, x*, y*, theta*, 0]
    obstacle  [x, y, theta, 0, x,  y,  theta,  r]

An obstacle is a vehicle already parked at its target. Its heading theta means nothing: the
original draws it uniformly in [-pi, pi) per obstacle during training (so the network learns to
ignore it) and sets it to 0 at inference; pass ``obstacle_heading`` to choose. Headings are
wrapped to [-pi, pi).

Node types are explicit (``SceneGraph.is_vehicle``, ``SceneGraph.node_type``: 0 vehicle, 1
obstacle). The last feature column still holds the obstacle radius, as in the original, but no
code here reads the node type from it (the original's ``x[:, -1] == 0`` test would take a
zero-radius obstacle for a vehicle, section 10 item 9).

Edges follow the PyG convention ``edge_index = [source j; target i]``; messages flow j -> i.
The paper's graph is dense within each scene: every ordered pair of distinct vehicles, plus one
edge from every obstacle to every vehicle. Obstacles receive no edges and there are no
self-loops. Options:

    vehicle_edges=False   only obstacle -> vehicle edges (the original's step-efficiency study);
    radius=R              keep an edge j -> i only if ||p_j - p_i|| - r_j <= R, with r_j the
                          obstacle radius (0 for a vehicle): a distance gate that keeps scenes
                          of 20-50 vehicles sparse. ``None`` (default) is the dense graph.

Edges are sorted by target node, then source node, and built without any Python loop over
scenes. The dense topology depends only on the per-scene counts, so it is cached per
(counts, vehicle_edges).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import torch

from multinav.world.batch import SceneBatch

NODE_FEATURES = 8
VEHICLE, OBSTACLE = 0, 1
ObstacleHeading = None | np.random.Generator | np.ndarray


@dataclass(frozen=True)
class SceneGraph:
    """A batch of scene graphs in PyG layout, plus the way back to padded vehicle slots.

    Attributes:
        x: node features (num_nodes, 8), float32; per scene its vehicles, then its obstacles.
        edge_index: (2, E) int64, rows [source j, target i], sorted by target.
        is_vehicle: (num_nodes,) bool, the node-type mask (True for vehicles).
        batch: (num_nodes,) int64, the scene of each node (non-decreasing).
        vehicle_slot: (num_vehicles,) int64, for each vehicle node in node order, its flat index
            ``b * slots + n`` into the padded (num_scenes, slots) layout.
        num_scenes: B.
        slots: N, the padded number of vehicle slots per scene.
    """

    x: torch.Tensor
    edge_index: torch.Tensor
    is_vehicle: torch.Tensor
    batch: torch.Tensor
    vehicle_slot: torch.Tensor
    num_scenes: int
    slots: int

    @property
    def num_nodes(self) -> int:
        return self.x.shape[0]

    @property
    def num_edges(self) -> int:
        return self.edge_index.shape[1]

    @property
    def node_type(self) -> torch.Tensor:
        """(num_nodes,) int64: 0 for a vehicle, 1 for an obstacle."""
        return (~self.is_vehicle).long()

    def to(self, device: torch.device | str) -> SceneGraph:
        t = lambda a: a.to(device)  # noqa: E731
        return SceneGraph(
            t(self.x), t(self.edge_index), t(self.is_vehicle), t(self.batch),
            t(self.vehicle_slot), self.num_scenes, self.slots,
        )  # fmt: skip

    def to_padded(self, node_values: torch.Tensor) -> torch.Tensor:
        """Scatter per-node values (num_nodes, ...) or per-vehicle values (num_vehicles, ...) into
        the padded (B, N, ...) layout; padded slots hold zeros."""
        if node_values.shape[0] == self.num_nodes and self.num_nodes != self.vehicle_slot.numel():
            node_values = node_values[self.is_vehicle]
        if node_values.shape[0] != self.vehicle_slot.numel():
            raise ValueError(
                f"expected {self.num_nodes} node or {self.vehicle_slot.numel()} vehicle rows, "
                f"got {node_values.shape[0]}"
            )
        tail = node_values.shape[1:]
        out = node_values.new_zeros((self.num_scenes * self.slots, *tail))
        out[self.vehicle_slot] = node_values
        return out.view(self.num_scenes, self.slots, *tail)


# ------------------------------------------------------------------------------------------ edges
def _dense_edges(n_vehicles: np.ndarray, n_obstacles: np.ndarray, vehicle_edges: bool) -> np.ndarray:
    """Edge index (2, E) of the dense scene graphs, sorted by target; see the module docstring."""
    n_nodes = n_vehicles + n_obstacles
    offsets = np.cumsum(n_nodes) - n_nodes
    scene = np.repeat(np.arange(n_vehicles.size), n_vehicles)  # scene of each vehicle
    local = np.arange(scene.size) - np.repeat(np.cumsum(n_vehicles) - n_vehicles, n_vehicles)
    target = offsets[scene] + local
    # in-degree of each vehicle: every other node of its scene, or only its scene's obstacles
    degree = (n_nodes - 1 if vehicle_edges else n_obstacles)[scene]
    k = np.arange(degree.sum()) - np.repeat(np.cumsum(degree) - degree, degree)
    if vehicle_edges:  # the k-th other node: skip the target itself
        source_local = k + (k >= np.repeat(local, degree))
    else:
        source_local = k + np.repeat(n_vehicles[scene], degree)
    source = np.repeat(offsets[scene], degree) + source_local
    return np.stack([source, np.repeat(target, degree)])


class _EdgeCache:
    """A small LRU cache of dense edge indices keyed by the per-scene counts."""

    def __init__(self, size: int = 32):
        self.size = size
        self._store: OrderedDict[tuple, torch.Tensor] = OrderedDict()

    def get(self, nv: np.ndarray, no: np.ndarray, vehicle_edges: bool) -> torch.Tensor:
        key = (nv.tobytes(), no.tobytes(), vehicle_edges)
        hit = self._store.get(key)
        if hit is None:
            hit = torch.from_numpy(_dense_edges(nv, no, vehicle_edges))
            self._store[key] = hit
            if len(self._store) > self.size:
                self._store.popitem(last=False)
        else:
            self._store.move_to_end(key)
        return hit


_EDGES = _EdgeCache()


def dense_edge_index(n_vehicles, n_obstacles, *, vehicle_edges: bool = True) -> torch.Tensor:
    """Edge index (2, E) of the paper's dense graphs for scenes with the given counts (cached)."""
    nv = np.ascontiguousarray(n_vehicles, dtype=np.int64)
    no = np.ascontiguousarray(n_obstacles, dtype=np.int64)
    return _EDGES.get(nv, no, vehicle_edges)


# ------------------------------------------------------------------------------------------ nodes
def _obstacle_headings(spec: ObstacleHeading, count: int) -> np.ndarray:
    if spec is None:
        return np.zeros(count)
    if isinstance(spec, np.random.Generator):
        return spec.uniform(-math.pi, math.pi, count)
    spec = np.asarray(spec, dtype=np.float64)
    if spec.shape != (count,):
        raise ValueError(f"obstacle_heading: expected shape ({count},), got {spec.shape}")
    return spec


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _check_counts(name: str, counts: np.ndarray, rows: int, width: int, arr: np.ndarray) -> None:
    if counts.ndim != 1 or (counts < 0).any():
        raise ValueError(f"{name} counts must be a 1-d array of non-negative integers")
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name}: expected shape (rows, {width}), got {arr.shape}")
    if counts.sum() != rows:
        raise ValueError(f"{name}: counts sum to {counts.sum()} but {rows} rows were given")


def build_graph(
    states: np.ndarray,
    targets: np.ndarray,
    n_vehicles: np.ndarray,
    obstacles: np.ndarray,
    n_obstacles: np.ndarray,
    *,
    vehicle_edges: bool = True,
    radius: float | None = None,
    obstacle_heading: ObstacleHeading = None,
    vehicle_slot: np.ndarray | None = None,
    slots: int | None = None,
) -> SceneGraph:
    """Graph of S scenes from flat per-scene arrays (the training layout).

    Args:
        states: (V, 4) vehicle states [x, y, psi, v], scene by scene.
        targets: (V, 3) vehicle targets [x*, y*, psi*].
        n_vehicles: (S,) vehicles per scene, summing to V.
        obstacles: (O, 3) obstacles [x, y, r], scene by scene.
        n_obstacles: (S,) obstacles per scene, summing to O.
        vehicle_edges, radius: the edge options of the module docstring.
        obstacle_heading: ``None`` (0, inference), a Generator (U[-pi, pi) per obstacle,
            training) or an (O,) array.
        vehicle_slot, slots: where each vehicle goes in the padded (S, slots) layout; by default
            its rank within its scene and ``slots = max(n_vehicles)``.
    """
    states, targets = np.asarray(states, np.float64), np.asarray(targets, np.float64)
    obstacles = np.asarray(obstacles, np.float64).reshape(-1, 3)
    nv, no = np.asarray(n_vehicles, np.int64), np.asarray(n_obstacles, np.int64)
    _check_counts("vehicle", nv, states.shape[0], 4, states)
    _check_counts("obstacle", no, obstacles.shape[0], 3, obstacles)
    if targets.shape != (states.shape[0], 3):
        raise ValueError(f"targets: expected shape ({states.shape[0]}, 3), got {targets.shape}")
    if nv.shape != no.shape:
        raise ValueError("n_vehicles and n_obstacles must have one entry per scene")
    if radius is not None and not radius > 0:
        raise ValueError(f"radius must be positive or None, got {radius}")
    n_scenes = nv.size

    vehicle_rows = np.concatenate(
        [states[:, :3], states[:, 3:4], targets, np.zeros((states.shape[0], 1))], 1
    )
    theta = _obstacle_headings(obstacle_heading, obstacles.shape[0])
    xy, r = obstacles[:, :2], obstacles[:, 2:3]
    zero = np.zeros_like(r)
    obstacle_rows = np.concatenate([xy, theta[:, None], zero, xy, theta[:, None], r], 1)
    features = np.concatenate([vehicle_rows, obstacle_rows])
    features[:, 2], features[:, 6] = _wrap(features[:, 2]), _wrap(features[:, 6])

    # Node order: scene by scene, vehicles then obstacles. Build it by sorting (scene, type).
    node_scene = np.concatenate([np.repeat(np.arange(n_scenes), nv), np.repeat(np.arange(n_scenes), no)])
    order = np.argsort(node_scene, kind="stable")  # stable: vehicles precede obstacles per scene
    x = torch.from_numpy(features[order].astype(np.float32))
    is_vehicle = torch.from_numpy(order < states.shape[0])
    batch = torch.from_numpy(node_scene[order])

    if radius is None:
        edge_index = dense_edge_index(nv, no, vehicle_edges=vehicle_edges)
    else:
        reach = np.where(order < states.shape[0], 0.0, features[order, 7])
        edge_index = _gated_edges(_dense_edges(nv, no, vehicle_edges), features[order, :2], reach, radius)
    if vehicle_slot is None:
        slots = int(nv.max(initial=0))
        rank = np.arange(nv.sum()) - np.repeat(np.cumsum(nv) - nv, nv)
        vehicle_slot = np.repeat(np.arange(n_scenes), nv) * slots + rank
    elif slots is None:
        raise ValueError("slots is required with vehicle_slot")
    return SceneGraph(x=x, edge_index=edge_index, is_vehicle=is_vehicle, batch=batch,
                      vehicle_slot=torch.from_numpy(np.asarray(vehicle_slot, np.int64)), num_scenes=n_scenes,
                      slots=int(slots))  # fmt: skip


def _gated_edges(edge_index: np.ndarray, pos: np.ndarray, reach: np.ndarray, radius: float) -> torch.Tensor:
    """The edges j -> i of ``edge_index`` with ||p_j - p_i|| - r_j <= ``radius`` (``reach`` r: an
    obstacle's radius, 0 for a vehicle)."""
    src, dst = edge_index
    gap = np.linalg.norm(pos[src] - pos[dst], axis=1) - reach[src]
    return torch.from_numpy(np.ascontiguousarray(edge_index[:, gap <= radius]))


def graph_from_batch(
    batch: SceneBatch,
    *,
    vehicle_edges: bool = True,
    radius: float | None = None,
    obstacle_heading: ObstacleHeading = None,
) -> SceneGraph:
    """Graph of a padded :class:`SceneBatch` (the closed-loop layout); padded slots are dropped.

    ``SceneGraph.to_padded`` maps per-vehicle outputs back to (B, N, ...).
    """
    vmask = np.asarray(batch.vehicle_mask, bool)
    omask = np.asarray(batch.obstacle_mask, bool)
    b, n = vmask.shape
    return build_graph(
        batch.states[vmask],
        batch.targets[vmask],
        vmask.sum(1),
        batch.obstacles[omask],
        omask.sum(1),
        vehicle_edges=vehicle_edges,
        radius=radius,
        obstacle_heading=obstacle_heading,
        vehicle_slot=np.flatnonzero(vmask),
        slots=n,
    )


EDGE_GEOMETRY_FEATURES = 5


def edge_geometry(x: torch.Tensor, edge_index: torch.Tensor) -> torch.Tensor:
    r"""Each edge's geometry in the frame of its receiving vehicle, from raw node features.

    For an edge :math:`j \to i`, with positions :math:`p`, headings :math:`\theta`, speeds
    :math:`v` and radii :math:`r` (0 for a vehicle), :math:`R_i` the rotation by
    :math:`-\theta_i`:

    .. math::
        g_{ij} = \bigl[\, R_i (p_j - p_i),\;\; \lVert p_j - p_i \rVert - r_j,\;\;
            v_j\,(\cos(\theta_j - \theta_i), \sin(\theta_j - \theta_i)) - (v_i, 0) \,\bigr]

    the offset (ahead, left), the distance to the neighbour's centre or an obstacle's edge, and the
    neighbour's velocity relative to the receiver. An obstacle's heading never enters (its speed
    is 0), so its random training heading leaks nothing. Every entry is invariant under a rigid
    motion of the whole scene.

    Shapes: x (num_nodes, 8), edge_index (2, E) [source; target] -> (E, 5).
    """
    source, target = edge_index
    x_i, x_j = x[target], x[source]
    offset = x_j[:, :2] - x_i[:, :2]
    cos_i, sin_i = torch.cos(x_i[:, 2]), torch.sin(x_i[:, 2])
    ahead = cos_i * offset[:, 0] + sin_i * offset[:, 1]
    left = cos_i * offset[:, 1] - sin_i * offset[:, 0]
    gap = torch.linalg.vector_norm(offset, dim=1) - x_j[:, 7]
    turn = x_j[:, 2] - x_i[:, 2]
    closing_ahead = x_j[:, 3] * torch.cos(turn) - x_i[:, 3]
    closing_left = x_j[:, 3] * torch.sin(turn)
    return torch.stack([ahead, left, gap, closing_ahead, closing_left], 1)
