"""The ``model`` block and the per-architecture overrides of ``architectures``.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from multinav.params.base import Block, PositiveFloat, PositiveInt


class ModelParams(Block):
    """Graph controller architectures (ORIGINAL_IMPLEMENTATION.md section 5).

    ``original`` (the released checkpoint) ignores these and keeps the checkpoint's own shape.
    """

    hidden: PositiveInt = 80
    """Node width d of the backbone; each residual block widens to 2 d inside."""
    blocks: PositiveInt = 2
    """Residual blocks of two graph layers each (paper: 2, i.e. L = 4 graph layers)."""
    latent: Annotated[int, Field(ge=2)] | None = None
    """U-Attention latent width K; ``null`` means K = the layer's output width (the released
    checkpoint); the original code asked for 512 and silently got the output width."""
    norm: Literal["batch", "layer", "none"] = "batch"
    """Normalisation everywhere (``batch`` is faithful; ``layer``/``none`` avoid BatchNorm over
    edges and on the 2-dim output)."""
    radius: PositiveFloat | None = None
    """Distance gate in metres: keep an edge j -> i only if ||p_j - p_i|| - r_j <= radius.
    ``null`` is the paper's dense graph. The model carries it (and its checkpoint), so training,
    evaluation, runtime and the figures all build its graphs with the same gate."""
    edge_geometry: bool = False
    """A deviation, for the U-Attention models and TransformerConv only (so set it under
    ``architectures``): every edge input also gets the pair's geometry in the receiving vehicle's
    frame (offset, gap to the edge, relative velocity; :func:`multinav.models.graph.edge_geometry`).
    The paper's edges see raw global coordinates only."""


TRAINABLE_ARCHITECTURES = (
    "agnn",
    "gain",
    "transformer",
    "edgeconv",
    "mlp",
    "agnn_no_concat",
    "agnn_no_unet",
)
"""Every architecture the ``train`` stage trains (the models registry holds their builders)."""
ArchName = Literal[TRAINABLE_ARCHITECTURES]


class ModelOverrides(Block):
    """Settings of one architecture that differ from the shared ``model`` block."""

    hidden: PositiveInt | None = None
    blocks: PositiveInt | None = None
    latent: Annotated[int, Field(ge=2)] | None = None
    norm: Literal["batch", "layer", "none"] | None = None
    radius: PositiveFloat | None = None
    edge_geometry: bool | None = None


EDGE_GEOMETRY_ARCHITECTURES = ("agnn", "agnn_no_concat", "agnn_no_unet", "transformer")
"""The architectures whose graph layer takes edge attributes: U-Attention and TransformerConv."""
