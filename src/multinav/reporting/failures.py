"""Why vehicles fail: of the evaluated vehicles, the share that reached the goal and the share
that ever collided, by vehicle count, read from the ``evaluate`` stage's episode tables.

A vehicle succeeds when it reached its goal and never collided, so these two shares say which of
the two a model's missing successes come from.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from multinav.reporting.paper import DISPLAY

GROUPS = (("1", 1, 1), ("2", 2, 2), ("3", 3, 3), ("4–6", 4, 6))


def failure_breakdown(eval_dir: Path, archs: Sequence[str]) -> dict[str, dict[str, dict[str, float]]]:
    """``arch -> vehicle group -> {vehicles, reached, collided, success}`` (shares of vehicles) for
    every arch with episode tables under ``eval_dir/{arch}/``."""
    out = {}
    for arch in archs:
        files = sorted((Path(eval_dir) / arch).glob("v*_o*.parquet"))
        if not files:
            continue
        counts = {name: np.zeros(4) for name, _, _ in GROUPS}  # vehicles, reached, collided, success
        for path in files:
            table = pq.read_table(path, columns=["n_vehicles", "reached", "collided", "success"])
            if table.num_rows == 0:
                continue
            n = table["n_vehicles"][0].as_py()
            group = next((name for name, lo, hi in GROUPS if lo <= n <= hi), None)
            if group is None:
                continue
            flags = [np.concatenate(table[c].to_pylist()) for c in ("reached", "collided", "success")]
            counts[group] += [len(flags[0]), *(f.sum() for f in flags)]
        out[arch] = {
            name: {"vehicles": int(c[0]), "reached": c[1] / c[0], "collided": c[2] / c[0], "success": c[3] / c[0]}
            for name, c in counts.items()
            if c[0]
        }
    return out


def failure_table(breakdown: dict[str, dict[str, dict[str, float]]]) -> str:
    """Markdown: one row per vehicle group, a ``reached / collided`` cell per model."""
    archs = list(breakdown)
    head = "| vehicles | " + " | ".join(DISPLAY.get(a, a) for a in archs) + " |"
    lines = [head, "|---|" + "---:|" * len(archs)]
    for name, _, _ in GROUPS:
        cells = [breakdown[a].get(name) for a in archs]
        if not any(cells):
            continue
        text = [f"{c['reached']:.3f} / {c['collided']:.3f}" if c else "–" for c in cells]
        lines.append(f"| {name} | " + " | ".join(text) + " |")
    return "\n".join(lines)
