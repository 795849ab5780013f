"""Row by row: success-to-goal and collisions per metre of any evaluated models side by side,
and in how many rows the A-GNN leads.

Each ``--metrics NAME=FILE`` is a per-combination metrics JSON as the experiment scripts write it
(``r{r}/{arch}.json`` of collision_mining.py, ``f{share}/{arch}.json`` of data_scaling.py). The
model named ``--lead`` (default ``agnn``) is checked against all the others with the report's
claim test (:func:`multinav.reporting.claims.best_in_rows`): best success in every row with 3+
vehicles (a tie is not a win), lowest collision rate in every row that has one (ties pass).
``--paper agnn ...`` adds the paper's Table I columns of those models (``paper agnn``, ...) for
reading beside ours; they take no part in the lead count.

    python experiments/compare_rows.py --metrics agnn=runs/geo/f1/agnn.json \\
        transformer=runs/shared3/r0/transformer.json mlp=runs/shared3/r0/mlp.json --out rows.md
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from multinav.reporting.claims import best_in_rows
from multinav.reporting.paper import TABLE1_MODELS, paper_results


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
    """The paper's Table I metrics of ``models`` in our layout, as ``paper {model}`` columns."""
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--metrics", nargs="+", required=True, help="NAME=FILE pairs")
    parser.add_argument("--lead", default="agnn", help="the model checked against all the others")
    parser.add_argument("--paper", nargs="*", default=[], choices=TABLE1_MODELS, help="the paper's columns to add")
    parser.add_argument("--out", type=Path, default=None, help="write the markdown here too")
    args = parser.parse_args()
    try:
        files = parse_pairs(args.metrics)
    except ValueError as err:
        parser.error(str(err))
    missing = [str(f) for f in files.values() if not f.is_file()]
    if missing:
        parser.error(f"no such metrics file: {', '.join(missing)}")
    if args.lead not in files:
        parser.error(f"--lead {args.lead} is not among the names {', '.join(files)}")
    metrics = {name: json.loads(f.read_text()) for name, f in files.items()}
    rows = {name: sorted(m) for name, m in metrics.items()}
    first = next(iter(rows.values()))
    if any(r != first for r in rows.values()):
        parser.error("the metrics files cover different combinations")

    if args.paper and not set(first) <= set(paper_results()["table1"]):
        parser.error("--paper: the paper's Table I lacks some of these combinations")
    result = lead(metrics, args.lead)
    metrics |= paper_columns(args.paper, first)
    won, rows3 = result["success_best_3plus"]
    low, rated = result["collisions_lowest"]
    text = (
        f"{args.lead}: best success in {won} of {rows3} rows with 3+ vehicles, "
        f"lowest collision rate in {low} of {rated} rows.\n\n"
        + "Files: " + ", ".join(f"{n} = `{f}`" for n, f in files.items()) + "\n\n"
        + row_table(metrics) + "\n"
    )  # fmt: skip
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
