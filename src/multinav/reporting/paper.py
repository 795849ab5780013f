"""The paper's published numbers (``paper_results.json``, transcribed from the LaTeX source).

- ``table1``: Table I, success-to-goal and collision rate of the five models (and the A-GNN's step
  efficiency), 25 (vehicles, obstacles) combinations, 4062 scenarios each;
- ``ablation``: supplementary Table II, the four U-Attention variants;
- ``runtime_seconds_per_step``: supplementary Table III, MPC and A-GNN seconds per step;
- ``original_code_on_checkpoint``: the authors' own inference and metrics code with the released
  checkpoint, run on this project's machine kind on 300 scenarios per combination (12 rows).

``scale_anchors.json`` holds the numbers beyond the paper that the scale grid is read against.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

TABLE1_MODELS = ("agnn", "gain", "transformer", "edgeconv", "mlp")
ABLATION_VARIANTS = ("agnn", "agnn_no_concat", "agnn_no_unet", "transformer")
REPORT_ORDER = (*TABLE1_MODELS, "agnn_no_concat", "agnn_no_unet", "original", "pursuit")  # every table's rows
DISPLAY = {
    "agnn": "A-GNN",
    "gain": "GAIN",
    "transformer": "TransformerConv",
    "edgeconv": "EdgeConv",
    "mlp": "No Graph (MLP)",
    "agnn_no_concat": "no concatenation",
    "agnn_no_unet": "no U-Net",
    "original": "released checkpoint",
    "expert": "MPC expert",
}


@cache
def paper_results() -> dict[str, Any]:
    text = resources.files("multinav.reporting").joinpath("paper_results.json").read_text()
    return json.loads(text)


def is_unseen(key: str) -> bool:
    """Whether the paper's training mix lacked this combination (the asterisked rows)."""
    return key in paper_results()["unseen_in_training"]


@cache
def scale_anchors() -> dict[str, Any]:
    """Published success rates at 8-50 vehicles (``scale_anchors.json``): ``{arena: {key: {name: value}}}``
    and their ``source``."""
    text = resources.files("multinav.reporting").joinpath("scale_anchors.json").read_text()
    return json.loads(text)
