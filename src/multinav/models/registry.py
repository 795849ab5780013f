"""Every architecture the paper compares, by name (``python -m multinav.models.registry`` prints
their parameter counts).

=================  ======================================================================
name               graph layer
=================  ======================================================================
``agnn``           U-Attention (the A-GNN)
``gain``           graph attention isomorphism (GATConv-based)
``transformer``    PyG TransformerConv, one head
``edgeconv``       PyG EdgeConv, max aggregation
``mlp``            no edges: a per-node Linear ("No Graph")
``agnn_no_concat`` U-Attention without the [x_i || x_j - x_i] concatenation (ablation)
``agnn_no_unet``   U-Attention with plain Linear query/key/value maps (ablation)
``original``       ``agnn`` with the authors' released weights (evaluated, never trained)
=================  ======================================================================

Later stages iterate over :data:`TRAINABLE` (train) or :data:`ARCHITECTURES` (evaluate).
"""

from __future__ import annotations

from collections.abc import Callable

from multinav.models.backbone import ConvFactory, GraphController
from multinav.models.layers import Norm
from multinav.params import EDGE_GEOMETRY_ARCHITECTURES, TRAINABLE_ARCHITECTURES, ModelParams

TRAINABLE: tuple[str, ...] = TRAINABLE_ARCHITECTURES  # the one list, kept in params/model.py
PRETRAINED: tuple[str, ...] = ("original",)
ARCHITECTURES: tuple[str, ...] = TRAINABLE + PRETRAINED
ORIGINAL_PARAMS = ModelParams(hidden=80, blocks=2, latent=None, norm="batch")
"""The released checkpoint's ``agnn``: width 80, two blocks, K = the layer width, BatchNorm."""


def _u_attention(latent: int | None, norm: Norm, **flags) -> ConvFactory:
    from multinav.models.u_attention import UAttention

    return lambda c_in, c_out: UAttention(c_in, c_out, latent, norm=norm, **flags)


def _gain(norm: Norm) -> ConvFactory:
    from multinav.models.gain import GAINConv

    return lambda c_in, c_out: GAINConv(c_in, c_out, norm)


def _baseline(name: str, edge_channels: int = 0) -> ConvFactory:
    from multinav.models import baselines

    if name == "transformer" and edge_channels:
        return lambda c_in, c_out: baselines.transformer_conv(c_in, c_out, edge_dim=edge_channels)
    return {
        "transformer": baselines.transformer_conv,
        "edgeconv": baselines.edge_conv,
        "mlp": baselines.NodeLinear,
    }[name]


def _edge_channels(p: ModelParams) -> int:
    from multinav.models.graph import EDGE_GEOMETRY_FEATURES

    return EDGE_GEOMETRY_FEATURES if p.edge_geometry else 0


_CONVS: dict[str, Callable[[ModelParams], ConvFactory]] = {
    "agnn": lambda p: _u_attention(p.latent, p.norm, edge_channels=_edge_channels(p)),
    "agnn_no_concat": lambda p: _u_attention(p.latent, p.norm, concat=False, edge_channels=_edge_channels(p)),
    "agnn_no_unet": lambda p: _u_attention(p.latent, p.norm, unet=False, edge_channels=_edge_channels(p)),
    "gain": lambda p: _gain(p.norm),
    "transformer": lambda p: _baseline("transformer", _edge_channels(p)),
    "edgeconv": lambda p: _baseline("edgeconv"),
    "mlp": lambda p: _baseline("mlp"),
}


_MEMBERS = {
    "agnn": "multinav.models.u_attention",
    "agnn_no_concat": "multinav.models.u_attention",
    "agnn_no_unet": "multinav.models.u_attention",
    "original": "multinav.models.u_attention",
    "gain": "multinav.models.gain",
    "transformer": "multinav.models.baselines",
    "edgeconv": "multinav.models.baselines",
    "mlp": "multinav.models.baselines",
}


def member_modules(name: str) -> tuple[str, ...]:
    """The modules whose code builds architecture ``name``'s layers beyond the registry's own
    imports (:mod:`multinav.provenance`): its graph layer's, and the edge features'."""
    check_architecture(name)
    return (_MEMBERS[name], "multinav.models.graph")


def check_architecture(name: str) -> None:
    """Raise a ``ValueError`` naming the valid choices if ``name`` is not an architecture."""
    if name not in ARCHITECTURES:
        raise ValueError(f"unknown architecture {name!r}; choose one of {', '.join(ARCHITECTURES)}")


def build_model(
    name: str,
    params: ModelParams | None = None,
    *,
    bounds: tuple[float, float] = (1.0, 0.8),
) -> GraphController:
    """A freshly initialised model of architecture ``name``; ``original`` is the released
    checkpoint's shape (:data:`ORIGINAL_PARAMS`, ``params`` ignored), untrained: its weights come
    from :func:`multinav.models.checkpoint.load_original`. ``bounds`` = (pedal_max, steer_max)
    scale the tanh output."""
    check_architecture(name)
    if name == "original":
        name, params = "agnn", ORIGINAL_PARAMS
    params = params or ModelParams()
    if params.edge_geometry and name not in EDGE_GEOMETRY_ARCHITECTURES:
        raise ValueError(
            f"edge_geometry is for {', '.join(EDGE_GEOMETRY_ARCHITECTURES)} only, not {name}"
        )
    return GraphController(
        _CONVS[name](params),
        hidden=params.hidden,
        blocks=params.blocks,
        norm=params.norm,
        bounds=bounds,
        edge_geometry=params.edge_geometry,
        radius=params.radius,
    )


def parameter_counts(params: ModelParams | None = None) -> dict[str, int]:
    """Trainable parameters of every architecture."""
    return {name: build_model(name, params).num_parameters() for name in ARCHITECTURES}


def main() -> None:
    counts = parameter_counts()
    width = max(map(len, counts))
    for name, count in counts.items():
        print(f"{name:<{width}}  {count:>9,}")


if __name__ == "__main__":
    main()
