"""Row by row: success-to-goal and collisions per metre of evaluated models side by side, and in
how many rows one of them leads (``multinav compare``).

Each input is a per-combination metrics JSON (``reports/metrics/{arch}.json``, or any run's). The
leader is checked against all the others with the report's claim test
(:func:`multinav.reporting.claims.best_in_rows`): best success in every row with 3+ vehicles (a tie
is not a win), lowest collision rate in every row that has one (ties pass). The paper's Table I
columns can be added for reading beside them; they take no part in the count.
"""

from __future__ import annotations

import json
from pathlib import Path

from multinav.reporting.claims import best_in_rows
from multinav.reporting.paper import paper_results


def parse_pairs(pairs: list[str]) -> dict[str, Path]:
    """``NAME=FILE`` strings -> {name: path}; a ``ValueError`` names the first bad one."""
    out: dict[str, Path] = {}
    for pair in pairs:
        name, sep, file = pair.partition("=")
        if not sep or not name or not file:
            raise ValueError(f"{pair!r}: expected NAME=FILE")
        if name in out:
            raise ValueError(f"{name!r} is given twice")
        out[name] = Path(file)
    return out


def paper_columns(models: list[str], rows: list[str]) -> dict[str, dict]:
    """The paper's Table I metrics of ``models`` in this layout, as ``paper {model}`` columns."""
    table = paper_results()["table1"]
    return {f"paper {m}": {k: table[k][m] for k in rows} for m in models}


def lead(metrics: dict[str, dict], leader: str) -> dict:
    """Rows with 3+ vehicles where ``leader`` has the best success; rows where its collision rate
    is the lowest; and the rows it misses, as (row, best rival, its value, the rival's)."""
    rivals = [m for m in metrics if m != leader]
    rows, behind = best_in_rows(metrics, leader, rivals, "success_to_goal", higher_is_better=True, min_vehicles=3)
    rated, above = best_in_rows(metrics, leader, rivals, "collision_rate", higher_is_better=False, strict=False)
    return {
        "success_best_3plus": [len(rows) - len(behind), len(rows)],
        "collisions_lowest": [len(rated) - len(above), len(rated)],
        "success_behind": [list(b) for b in behind],
        "collisions_above": [list(a) for a in above],
    }


def row_table(metrics: dict[str, dict]) -> str:
    """Markdown: one line per combination, success then collisions per metre of every model."""
    names = list(metrics)
    keys = list(next(iter(metrics.values())))
    head = " | ".join(f"{n} success" for n in names) + " | " + " | ".join(f"{n} coll./m" for n in names)
    lines = [f"| row | {head} |", "|---|" + "---:|" * (2 * len(names))]
    for key in keys:
        success = [f"{metrics[n][key]['success_to_goal']:.3f}" for n in names]
        rates = [metrics[n][key]["collision_rate"] for n in names]
        cells = success + ["–" if r is None else f"{r:.2e}" for r in rates]
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def comparison(files: dict[str, Path], leader: str = "agnn", paper: list[str] = ()) -> tuple[str, dict]:
    """The markdown comparison of the metrics ``files`` ({name: path}) and the lead counts;
    a ``ValueError`` names what is wrong before anything is computed."""
    missing = [str(f) for f in files.values() if not Path(f).is_file()]
    if missing:
        raise ValueError(f"no such metrics file: {', '.join(missing)}")
    if leader not in files:
        raise ValueError(f"the leader {leader} is not among the names {', '.join(files)}")
    metrics = {name: json.loads(Path(f).read_text()) for name, f in files.items()}
    rows = {name: sorted(m) for name, m in metrics.items()}
    first = next(iter(rows.values()))
    if any(r != first for r in rows.values()):
        raise ValueError("the metrics files cover different combinations")
    if paper and not set(first) <= set(paper_results()["table1"]):
        raise ValueError("the paper's Table I lacks some of these combinations")
    result = lead(metrics, leader)
    metrics |= paper_columns(list(paper), first)
    won, rows3 = result["success_best_3plus"]
    low, rated = result["collisions_lowest"]
    text = (
        f"{leader}: best success in {won} of {rows3} rows with 3+ vehicles, "
        f"lowest collision rate in {low} of {rated} rows.\n\n"
        + "Files: " + ", ".join(f"{n} = `{f}`" for n, f in files.items()) + "\n\n"
        + row_table(metrics) + "\n"
    )  # fmt: skip
    return text, result
