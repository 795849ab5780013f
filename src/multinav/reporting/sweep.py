"""A sweep's table and figure from DVC experiments (``multinav sweep``).

A sweep is a set of DVC experiments that differ in one params key, for example

    dvc exp run --queue -S train.data_fraction=0.25 evaluate@agnn evaluate@mlp
    dvc exp run --queue -S train.seed=1
    dvc queue start

Each experiment is a commit holding its ``reports/summary/{arch}.json`` (the evaluate stage's
summaries) and ``reports/headline.json`` (their successes, the metrics file), so ``dvc exp show
--json`` lists every point with the key's value in ``params.yaml``, and the commit gives every
model's summary (experiments of older commits have the summaries as metrics themselves). This
module reads that listing, groups the points by the key's value and writes one line per value, one
column per model. Several points at one value (seeds at a data share, say) give the mean, the
sample standard deviation and their count. Seeds are the only other keys pooled so: points that
also differ in another key that changes results (a scenario count, a second data share) get lines
of their own, named by those keys, and no line "all". Queued, running and failed experiments are
left out: ``dvc exp show`` gives them their baseline's metrics.
"""

from __future__ import annotations

import json
import math
import subprocess
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from multinav.reporting.dvc_metrics import HEADLINE, controller_of

SUMMARY_DIR = "reports/summary/"
"""Where the evaluate stage writes each controller's summary, ``{arch}.json``: metrics files
themselves in experiments made before ``reports/headline.json``."""

SAME_RESULTS = ("profile", "label.backend", "evaluate.batch_size", "evaluate.chunk_scenes")
"""Keys that change how a stage runs but not its numbers (with every ``*.n_jobs``)."""


def pooled(key: str) -> bool:
    """Whether points that differ in ``key`` share a line: seeds (replicates) and the keys of
    :data:`SAME_RESULTS`."""
    return key.endswith((".seed", ".n_jobs")) or key in SAME_RESULTS


@dataclass(frozen=True)
class Point:
    """One experiment (or the baseline commit): its name, params and summaries by model."""

    name: str
    params: dict[str, object]
    """Dotted keys of ``params.yaml``: ``{"train.data_fraction": 0.25, ...}``."""
    summaries: dict[str, dict[str, float | None]]


def _flatten(tree: dict, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out |= _flatten(value, f"{prefix}{key}.")
        else:
            out[f"{prefix}{key}"] = value
    return out


def _point(name: str, data: dict, rev: str = "") -> Point:
    params = _flatten(data.get("params", {}).get("params.yaml", {}).get("data", {}) or {})
    summaries = {}
    for path, entry in (data.get("metrics") or {}).items():
        if path.startswith(SUMMARY_DIR) and path.endswith(".json") and entry.get("data"):  # before headline.json
            summaries[Path(path).stem] = entry["data"]
        elif path == HEADLINE and entry.get("data") and rev:
            summaries |= committed_summaries(rev, [controller_of(k) for k in entry["data"]])
    return Point(name, params, summaries)


def committed_summaries(rev: str, controllers: Sequence[str], repo: Path = Path(".")) -> dict[str, dict]:
    """Each controller's ``reports/summary/{controller}.json`` in commit ``rev`` (an experiment is a
    commit; its summaries are committed outputs), where the commit holds it."""
    found = {}
    for controller in controllers:
        shown = subprocess.run(["git", "show", f"{rev}:{SUMMARY_DIR}{controller}.json"], cwd=repo,
                               capture_output=True, text=True)  # fmt: skip
        if shown.returncode == 0:
            found[controller] = json.loads(shown.stdout)
    return found


def read_points(listing: list[dict], baseline: bool = True) -> list[Point]:
    """The points of a ``dvc exp show --json`` listing: every experiment of every listed commit,
    and with ``baseline`` the commits themselves (the workspace is left out: it is a copy of one
    of them or unfinished work). Experiments that failed, have no data or have not finished (a
    queue's ``executor.state`` other than ``success``) are skipped."""
    points = []
    for commit in listing:
        if commit.get("rev") == "workspace":
            continue
        if baseline and commit.get("data") and not commit.get("error"):
            points.append(_point(commit.get("name") or commit["rev"][:7], commit["data"], commit["rev"]))
        for experiment in commit.get("experiments") or []:
            if (experiment.get("executor") or {}).get("state", "success") != "success":
                continue
            for rev in experiment.get("revs") or []:
                if rev.get("data") and not rev.get("error"):
                    points.append(_point(rev.get("name") or rev["rev"][:7], rev["data"], rev["rev"]))
    return points


def dvc_experiments(repo: Path = Path(".")) -> list[dict]:
    """``dvc exp show --json`` of ``repo`` (every experiment of HEAD), parsed."""
    done = subprocess.run(["dvc", "exp", "show", "--json"], cwd=repo, capture_output=True, text=True)
    if done.returncode != 0:
        raise ValueError(f"dvc exp show failed: {done.stderr.strip() or done.stdout.strip()}")
    return json.loads(done.stdout)


@dataclass(frozen=True)
class Cell:
    """The metric of one model at one value of the swept key, over the points there."""

    mean: float | None
    sd: float | None
    n: int

    def __str__(self) -> str:
        if self.mean is None:
            return "–"
        if self.n == 1:
            return f"{self.mean:.3f}"
        return f"{self.mean:.3f} ± {self.sd:.3f} ({self.n})"


def _cell(values: Sequence[float]) -> Cell:
    if not values:
        return Cell(None, None, 0)
    mean = sum(values) / len(values)
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1)) if len(values) > 1 else 0.0
    return Cell(mean, sd, len(values))


def _order(value: object) -> tuple:
    """Numbers first, in order, then everything else by its text."""
    number = isinstance(value, (int, float))
    return (not number, value if number else 0, "" if number else str(value))


def sweep(points: Iterable[Point], key: str, metric: str, models: Sequence[str] = ()) -> dict:
    """``{"key", "metric", "models", "values", "cells": {value: {model: Cell}}, "points": {value:
    [names]}}``: the points grouped by their value of ``key`` (sorted), the mean of ``metric`` per
    model in each group, and the mean over all points per model (``"all"``). ``models`` defaults to
    every model whose summary differs between the points: an experiment that reruns only some
    stages carries the others' summaries over unchanged, and a column of them would read as
    measured at every value. Those are listed as ``"unchanged"`` (with one point, or when no summary
    differs, every model is kept). A ``ValueError`` names a key or metric no point has."""
    points = list(points)
    if not points:
        raise ValueError("no finished experiments to read (run `dvc exp run --queue ...` and `dvc queue start`)")
    if not any(key in p.params for p in points):
        raise ValueError(f"no experiment has the params key {key!r}")
    found = sorted({m for p in points for m in p.summaries})
    varied = [m for m in found if len({json.dumps(p.summaries.get(m), sort_keys=True) for p in points}) > 1]
    if models:
        models, unchanged = list(models), []
    elif varied:
        models, unchanged = varied, [m for m in found if m not in varied]
    else:
        models, unchanged = found, []
    present = {name for p in points for s in p.summaries.values() for name in s}
    if metric not in present:
        raise ValueError(f"no summary has the metric {metric!r} (there are: {', '.join(sorted(present)) or 'none'})")
    swept = [p for p in points if key in p.params]
    others = sorted(k for k in {k for p in swept for k in p.params} if k != key and not pooled(k)
                    and len({json.dumps(p.params.get(k), sort_keys=True) for p in swept}) > 1)  # fmt: skip
    groups: dict[object, list[Point]] = {}
    for p in swept:
        value = p.params[key]
        row = (value, ", ".join(f"{k}={p.params.get(k)}" for k in others)) if others else value
        groups.setdefault(row, []).append(p)
    values = sorted(groups, key=lambda row: (_order(row[0]), row[1]) if others else _order(row))

    def column(group: list[Point], model: str) -> Cell:
        found = [p.summaries.get(model, {}).get(metric) for p in group]
        return _cell([float(v) for v in found if v is not None])

    cells = {v: {m: column(groups[v], m) for m in models} for v in values}
    if not others:
        cells["all"] = {m: column([p for v in values for p in groups[v]], m) for m in models}
    return {
        "key": key,
        "metric": metric,
        "models": models,
        "unchanged": unchanged,
        "others": others,
        "values": values,
        "cells": cells,
        "points": {v: [p.name for p in groups[v]] for v in values},
    }


def sweep_table(result: dict, display: dict[str, str] | None = None) -> str:
    """Markdown: one line per value of the key, one column per model, the mean over all last."""
    display = display or {}
    models, split = result["models"], bool(result.get("others"))
    head = f"| {result['key']} | " + ("with | " if split else "") + "experiments | "
    lines = [head + " | ".join(display.get(m, m) for m in models) + " |",
             "|---|" + ("---|" if split else "") + "---|" + "---:|" * len(models)]  # fmt: skip
    for row in result["values"]:
        names = ", ".join(result["points"][row])
        if len(names) > 60:  # a line stays readable: the names are in the json
            names = f"{len(result['points'][row])} experiments"
        label = f"{row[0]} | {row[1]}" if split else f"{row}"
        lines.append(f"| {label} | {names} | " + " | ".join(str(result["cells"][row][m]) for m in models) + " |")
    if "all" in result["cells"]:
        lines.append("| all | | " + " | ".join(str(result["cells"]["all"][m]) for m in models) + " |")
    return "\n".join(lines)


def sweep_json(result: dict) -> dict:
    """``result`` with plain values, for a JSON file beside the table."""
    def text(row: object) -> str:
        return f"{row[0]} with {row[1]}" if isinstance(row, tuple) else str(row)

    cells = {text(v): {m: vars(c) for m, c in row.items()} for v, row in result["cells"].items()}
    points = {text(value): names for value, names in result["points"].items()}
    return {**result, "values": [text(v) if isinstance(v, tuple) else v for v in result["values"]],
            "cells": cells, "points": points}  # fmt: skip
