"""A trained model as a closed-loop controller of padded scene batches.

    policy = Policy.load("original")            # or a registry name's checkpoint path
    controls = policy(batch)                    # SceneBatch -> np.ndarray (B, N, 2)

``controls[b, n] = [pedal, steering]`` for every real vehicle slot, inside the control box by
construction; padded slots (``batch.vehicle_mask == False``) hold 0. The call builds the scene
graph (dense, or as configured), runs the model in eval mode under ``torch.inference_mode`` (the
folded fast path of :mod:`multinav.models.inference` where it applies) and returns float64.
It never changes the model's weights or mode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from multinav.models.backbone import GraphController
from multinav.models.graph import SceneGraph, graph_from_batch
from multinav.models.inference import DenseLayout, compile_controller
from multinav.models.u_attention import Attention
from multinav.world.batch import SceneBatch


class Policy:
    """``policy(batch) -> (B, N, 2)`` controls of a :class:`GraphController`.

    Args:
        model: the network (its current weights are snapshotted for the fast path).
        vehicle_edges: ``False`` drops vehicle -> vehicle edges (the step-efficiency study).
        radius: distance gate of the graph in metres; default: the model's own (``model.radius``,
            ``None`` for the paper's dense graph).
        device: where the forward runs; the folded fast path is used on the CPU.
    """

    def __init__(
        self,
        model: GraphController,
        *,
        vehicle_edges: bool = True,
        radius: float | None = None,
        device: str | torch.device = "cpu",
    ):
        self.model = model
        self.vehicle_edges = vehicle_edges
        self.radius = radius if radius is not None else getattr(model, "radius", None)
        self.device = torch.device(device)
        if self.device.type == "cpu":
            self._forward = compile_controller(model)
        else:
            self._forward = self._module_forward

    @classmethod
    def load(cls, source: str | Path, **kwargs) -> Policy:
        """``"original"`` (the released weights) or the path of a :func:`save_checkpoint` file."""
        from multinav.models.checkpoint import load_checkpoint, load_original

        model = load_original() if str(source) == "original" else load_checkpoint(source)[0]
        return cls(model, **kwargs)

    def graph(self, batch: SceneBatch) -> SceneGraph:
        return graph_from_batch(batch, vehicle_edges=self.vehicle_edges, radius=self.radius)

    def _module_forward(self, x: torch.Tensor, edge_index: torch.Tensor, dense: DenseLayout | None = None
                        ) -> torch.Tensor:  # fmt: skip
        training = self.model.training
        self.model.to(self.device).eval()
        try:
            with torch.inference_mode():
                return self.model(x.to(self.device), edge_index.to(self.device)).cpu()
        finally:
            self.model.train(training)

    def dense_layout(self, batch: SceneBatch) -> DenseLayout | None:
        """The layout of ``batch``'s graph where it is dense and every scene has the same counts
        (no padded slot), else None."""
        if self.radius is not None or not (batch.vehicle_mask.all() and batch.obstacle_mask.all()):
            return None
        (b, n), m = batch.vehicle_mask.shape, batch.obstacle_mask.shape[1]
        return DenseLayout(b, n, m, self.vehicle_edges)

    def __call__(self, batch: SceneBatch) -> np.ndarray:
        graph = self.graph(batch)
        controls = self._forward(graph.x, graph.edge_index, self.dense_layout(batch))
        return graph.to_padded(controls[graph.is_vehicle]).numpy().astype(np.float64)

    def attention(self, batch: SceneBatch) -> tuple[SceneGraph, list[Attention]]:
        """The graph and each layer's attention (logits and softmax weights per edge)."""
        graph = self.graph(batch)
        training = self.model.training
        self.model.eval()
        try:
            with torch.inference_mode():
                _, attention = self.model(graph.x, graph.edge_index, return_attention=True)
        finally:
            self.model.train(training)
        return graph, attention
