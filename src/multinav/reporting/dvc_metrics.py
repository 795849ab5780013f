"""``reports/headline.json``: every controller's mean success in one metrics file (stage ``headline``).

DVC names a metric column by its key, and prefixes the file's path only where two files share a
key. The evaluate stages' ``reports/summary/{arch}.json`` all hold the same keys, so as metrics
they gave 40-character columns and an experiment took hundreds; here each controller's success is
one key under a short name (:data:`SHORT`), rounded to :data:`DIGITS` decimals (``dvc exp show``
ignores ``--precision`` without ``--csv``, DVC 3.67), so that an experiment of the seven trained
models and two short params fits 120 columns. The summaries stay stage
outputs (``dvc metrics show reports/summary/agnn.json``); ``multinav sweep`` reads them from each
experiment's commit.
"""

from __future__ import annotations

import json
from pathlib import Path

from multinav.files import METRIC_DIGITS, write_json

HEADLINE = "reports/headline.json"
DIGITS = 3
"""Decimals of a headline success: a mean over 25 rows of 10 to 4,000 episodes each."""
SHORT = {"transformer": "tconv", "edgeconv": "edge", "agnn_no_concat": "no_cat", "agnn_no_unet": "no_unet",
         "original": "released"}  # fmt: skip
"""Column names that differ from the controller's: the rest keep theirs (agnn, gain, mlp, pursuit)."""


def short_name(controller: str) -> str:
    return SHORT.get(controller, controller)


def controller_of(short: str) -> str:
    """The controller a headline key names."""
    return {v: k for k, v in SHORT.items()}.get(short, short)


def write_headline(summary_dir: Path, out: Path) -> dict[str, float]:
    """``{short name: success}`` for every ``summary_dir/{controller}.json``."""
    summaries = {p.stem: json.loads(p.read_text()) for p in sorted(Path(summary_dir).glob("*.json"))}
    if not summaries:
        raise ValueError(f"{summary_dir}: no controller summaries (run the evaluate stages first)")
    headline = {short_name(name): round(summary["success"], DIGITS) for name, summary in summaries.items()}
    write_json(out, headline, METRIC_DIGITS)
    return headline
