"""The paper's claims, checked on this run, and the gap to its numbers.

Every check reads the evaluate metrics (arch -> combination -> metric -> value) and answers with
the rows where a claim fails, so a reader sees at once whether the run reproduces the paper and
where it does not:

- the A-GNN has the highest success-to-goal of the five models in every row with three or more
  vehicles, and the lowest collision rate in every row where collisions can happen;
- trained on at most three vehicles, it keeps its success on four to six;
- each U-Attention component helps: the A-GNN beats both ablations;
- per model, the mean and the worst difference from the paper's success column.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from multinav.reporting.paper import ABLATION_VARIANTS, DISPLAY, TABLE1_MODELS, paper_results
from multinav.world.combinations import combination_counts, combination_order

Metrics = Mapping[str, Mapping[str, Mapping[str, float | None]]]


def _value(ours: Metrics, arch: str, key: str, metric: str) -> float | None:
    return ours.get(arch, {}).get(key, {}).get(metric)


def _rows(ours: Metrics, models: Sequence[str], metric: str) -> list[str]:
    """Combinations where every one of ``models`` has a value of ``metric``."""
    keys = set.intersection(*(set(ours.get(m, {})) for m in models))
    return combination_order(k for k in keys if all(_value(ours, m, k, metric) is not None for m in models))


def best_in_rows(
    ours: Metrics,
    arch: str,
    rivals: Sequence[str],
    metric: str,
    *,
    higher_is_better: bool,
    min_vehicles: int = 1,
    strict: bool = True,
) -> tuple[list[str], list[tuple[str, str, float, float]]]:
    """Rows checked, and the rows where ``arch`` is not best: (row, best rival, ours, its).

    With ``strict`` a tie with a rival is a failure (the claim "beats"); without, a tie passes
    (the claim "is the lowest", where several models may have no collision at all).
    """
    rivals = [r for r in rivals if r in ours]
    if not rivals:
        return [], []
    rows = [k for k in _rows(ours, [arch, *rivals], metric) if combination_counts(k)[0] >= min_vehicles]
    failures = []
    for key in rows:
        mine = _value(ours, arch, key, metric)
        values = {r: _value(ours, r, key, metric) for r in rivals}
        rival = (max if higher_is_better else min)(values, key=values.__getitem__)
        ahead, behind = (mine, values[rival]) if higher_is_better else (values[rival], mine)
        if ahead < behind or (strict and ahead == behind):
            failures.append((key, rival, mine, values[rival]))
    return rows, failures


def gap_to_paper(ours: Metrics, arch: str, table: str = "table1") -> tuple[int, float, str, float] | None:
    """(rows, mean ours − paper, worst row, its difference) of success-to-goal, or None."""
    paper = paper_results()[table]
    diffs = {
        k: v - paper[k][arch]["success_to_goal"]
        for k in combination_order(ours.get(arch, {}))
        if (v := _value(ours, arch, k, "success_to_goal")) is not None
        and paper.get(k, {}).get(arch, {}).get("success_to_goal") is not None
    }
    if not diffs:
        return None
    worst = min(diffs, key=diffs.__getitem__)
    return len(diffs), sum(diffs.values()) / len(diffs), worst, diffs[worst]


def _mean(ours: Metrics, arch: str, keys: Sequence[str], metric: str) -> float | None:
    values = [v for k in keys if (v := _value(ours, arch, k, metric)) is not None]
    return sum(values) / len(values) if values else None


def _verdict(rows: Sequence[str], failures: Sequence) -> str:
    if not rows:
        return "not checked (no row has a value for every model)"
    if not failures:
        return f"**holds** in all {len(rows)} rows"
    return f"**fails** in {len(failures)} of {len(rows)} rows"


def _failure_list(failures, metric: str) -> str:
    fmt = "{:.2e}" if metric == "collision_rate" else "{:.3f}"
    items = [
        f"{key} ({fmt.format(mine)} vs {DISPLAY.get(rival, rival)} {fmt.format(theirs)})"
        for key, rival, mine, theirs in failures
    ]
    return ": " + ", ".join(items) if items else ""


def claims_section(ours: Metrics) -> str:
    """Markdown: each claim with its verdict and failing rows, then the gap to the paper."""
    if "agnn" not in ours:
        return "No A-GNN metrics in this run: nothing to check."
    rivals = [m for m in TABLE1_MODELS[1:] if m in ours]
    lines = []

    rows, fails = best_in_rows(ours, "agnn", rivals, "success_to_goal", higher_is_better=True, min_vehicles=3)
    lines.append(
        "- The A-GNN's success-to-goal beats every baseline in every row with 3 or more vehicles: "
        f"{_verdict(rows, fails)}{_failure_list(fails, 'success_to_goal')}."
    )
    rows, fails = best_in_rows(ours, "agnn", rivals, "collision_rate", higher_is_better=False, strict=False)
    lines.append(
        "- Its collision rate is the lowest of the five models (rows where collisions are possible): "
        f"{_verdict(rows, fails)}{_failure_list(fails, 'collision_rate')}."
    )

    seen = [k for k in ours["agnn"] if combination_counts(k)[0] <= 3]
    unseen = [k for k in ours["agnn"] if 4 <= combination_counts(k)[0] <= 6]
    if seen and unseen:
        paper = paper_results()["table1"]
        mine_seen = _mean(ours, "agnn", seen, "success_to_goal")
        mine_unseen = _mean(ours, "agnn", unseen, "success_to_goal")
        ref_unseen = [paper[k]["agnn"]["success_to_goal"] for k in unseen if k in paper]
        best_rival = max(
            ((r, m) for r in rivals if (m := _mean(ours, r, unseen, "success_to_goal")) is not None),
            key=lambda item: item[1],
            default=None,
        )
        text = (
            f"- Generalisation to 4–6 vehicles (never trained on): mean A-GNN success {mine_unseen:.3f} "
            f"over {len(unseen)} rows, against {mine_seen:.3f} on 1–3 vehicles"
        )
        if ref_unseen:
            text += f"; the paper's mean over the same rows is {sum(ref_unseen) / len(ref_unseen):.3f}"
        if best_rival:
            text += f"; the best baseline there, {DISPLAY[best_rival[0]]}, reaches {best_rival[1]:.3f}"
        lines.append(text + ".")

    for variant in ABLATION_VARIANTS[1:3]:
        if variant in ours:
            rows, fails = best_in_rows(ours, "agnn", [variant], "success_to_goal", higher_is_better=True)
            lines.append(
                f"- The A-GNN beats its ablation *{DISPLAY[variant]}* in success-to-goal: "
                f"{_verdict(rows, fails)}{_failure_list(fails, 'success_to_goal')}."
            )

    gap_lines = [
        "",
        "Gap to the paper's success-to-goal, ours − paper, over the rows both have:",
        "",
        "| model | rows | mean difference | worst row | its difference |",
        "|---|---:|---:|---|---:|",
    ]
    for arch in (*TABLE1_MODELS, *ABLATION_VARIANTS[1:3]):
        gap = gap_to_paper(ours, arch, "table1" if arch in TABLE1_MODELS else "ablation")
        if gap:
            n, mean, worst, diff = gap
            gap_lines.append(f"| {DISPLAY[arch]} | {n} | {mean:+.3f} | {worst} | {diff:+.3f} |")
    return "\n".join(lines + gap_lines)
