"""Why the A-GNN as published falls short at this scale: the training-gap study, from committed runs.

Each point is a committed variant (``multinav variant NAME --models data/models --labels
data/labels``) of the paper's A-GNN as published (no per-architecture option, no mining) whose
``training.json`` records what its training consumed. A point differs from the committed run in
what the study varies: the label source (the ``slsqp_fd`` expert, or a trained controller through
``expert.solver: policy``), the volume (``sample.train``), the distinct scenes at a given volume
(``label.keep_every``), the targets (``train.teacher``), the starting weights (``train.init``) and
the schedule. A point whose training kept snapshots (``train.snapshot_every``, evaluated by the
``curve`` stage and kept in the variant's ``metrics/curve/agnn.json``) adds its budget curve:
closed-loop success at each snapshot against the sample passes so far. The study writes a table
of every point and of every curve, a figure of closed-loop success against samples, distinct
scenes and sample passes (the released checkpoint and the committed baselines as lines, the
curves as lines through their snapshots), and the comparisons the points allow, each computed
from them. The points are read in :mod:`multinav.reporting.gap_points`, the comparisons made in
:mod:`multinav.reporting.gap_findings`.
"""

from __future__ import annotations

import os
from pathlib import Path

from multinav.reporting.claims import best_in_rows
from multinav.reporting.gap_findings import comparisons, equal_budget_volume_findings, partial_findings
from multinav.reporting.gap_points import (
    BASELINES,
    RELEASED_SAMPLE_PASSES,
    CommittedRun,
    Point,
    count,
    references,
    row_references,
    row_success,
    study_points,
)
from multinav.reporting.gap_shift import shift_section
from multinav.reporting.gap_weights import footprint, footprint_finding, footprint_table, state_dict_of


def baseline_success(metrics_dir: Path) -> dict[str, tuple[tuple[str, float], ...]]:
    """The committed baselines' per-row success (:func:`row_success` of ``metrics_dir/{arch}.json``),
    those that have any."""
    found = {name: row_success(Path(metrics_dir) / f"{name}.json") for name in BASELINES}
    return {name: rows for name, rows in found.items() if rows}


def ahead_of_baselines(success: tuple[tuple[str, float], ...],
                       baselines: dict[str, tuple[tuple[str, float], ...]]) -> tuple[int, int] | None:  # fmt: skip
    """The paper's claim for a controller's per-row ``success`` (:func:`row_success`): of the rows
    with 3+ vehicles that it and every baseline of ``baselines`` (:func:`baseline_success`) were
    evaluated on, how many it beats every baseline in (:func:`~multinav.reporting.claims.best_in_rows`,
    a tie failing), and how many there are; None without per-row success or a baseline."""
    if not success or not baselines:
        return None
    controllers = {"point": success, **baselines}
    ours = {name: {row: {"success_to_goal": s} for row, s in rows} for name, rows in controllers.items()}
    rows, failures = best_in_rows(ours, "point", BASELINES, "success_to_goal", higher_is_better=True, min_vehicles=3)
    return (len(rows) - len(failures), len(rows)) if rows else None


def study_table(points: list[Point], refs: dict[str, dict], metrics_dir: Path | None = None) -> str:
    """Markdown: a line per point, then the committed run's lines for reference. With the committed
    run's per-row ``metrics_dir``, each point's count of the 3+ rows where it beats every baseline."""
    baselines = baseline_success(metrics_dir) if metrics_dir is not None else {}
    lines = ["| point | labels | samples | scenes | kept | start | sample passes | epochs | training time | "
             "test scenes per row | success | success 3+ | 3+ rows ahead of every baseline | collisions per m |",
             "|---|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for p in points:
        time = "–" if p.seconds is None else f"{p.seconds / 60:.0f} min"
        kept = "all" if p.keep_every == 1 else f"1/{p.keep_every}"
        ahead = ahead_of_baselines(p.row_success, baselines)
        lines.append(f"| `{p.name}` | {p.labels} | {count(p.samples)} | {count(p.scenes)} | {kept} | {p.start} | "
                     f"{count(p.sample_passes)} | {p.epochs or '–'} | {time} | {p.per_row} | {p.success:.3f} | "
                     f"{p.success_3plus:.3f} | {'–' if ahead is None else f'{ahead[0]} of {ahead[1]}'} | "
                     f"{p.collisions_per_m:.2e} |")  # fmt: skip
    for name, s in refs.items():
        label = {"original": "released checkpoint", "agnn": "committed A-GNN (expert labels)"}.get(name, name)
        ahead = (ahead_of_baselines(row_success(Path(metrics_dir) / f"{name}.json"), baselines)
                 if metrics_dir is not None and name not in BASELINES else None)  # fmt: skip
        claim = "" if ahead is None else f"{ahead[0]} of {ahead[1]}"
        lines.append(f"| {label} (committed run) | | | | | | | | | | {s['success']:.3f} | {s['success_3plus']:.3f} | "
                     f"{claim} | {s['collisions_per_m']:.2e} |")  # fmt: skip
    return "\n".join(lines)


def partial_table(points: list[Point], metrics_dir: Path) -> str:
    """Markdown: a line per point evaluated on part of the rows, with the released checkpoint and
    the committed A-GNN on the same rows; empty without any."""
    lines = []
    for p in points:
        refs = row_references(metrics_dir, p.rows)
        there = [f"{refs[name]:.3f}" if name in refs else "–" for name in ("original", "agnn")]
        lines.append(f"| `{p.name}` | {p.labels} | {', '.join(p.trained_on)} | {', '.join(p.rows)} | "
                     f"{count(p.samples)} | {count(p.scenes)} | {count(p.sample_passes)} | {p.epochs or '–'} | "
                     f"{'–' if p.seconds is None else f'{p.seconds / 60:.0f} min'} | {p.per_row} | "
                     f"{p.success:.3f} | {there[0]} | {there[1]} |")  # fmt: skip
    if not lines:
        return ""
    return "\n".join(["| point | labels | trained on | rows | samples | scenes | sample passes | epochs | "
                      "training time | test scenes per row | success on its rows | released checkpoint there | "
                      "committed A-GNN there |", "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
                      *lines])  # fmt: skip


def curve_table(points: list[Point]) -> str:
    """Markdown: a line per evaluated snapshot of every point that kept some; empty without any."""
    lines = []
    for p in points:
        for s in p.curve:
            loss = "–" if s.val_loss is None else f"{s.val_loss:.4f}"
            plus = "–" if s.success_3plus is None else f"{s.success_3plus:.3f}"
            lines.append(f"| `{p.name}` | {s.epoch} | {count(s.sample_passes)} | "
                         f"{s.sample_passes / RELEASED_SAMPLE_PASSES:.1%} | {loss} | {s.success:.3f} | {plus} |")
    if not lines:
        return ""
    return "\n".join(["| point | epoch | sample passes | of the released budget | validation loss | success | "
                      "success 3+ |", "|---|---:|---:|---:|---:|---:|---:|", *lines])  # fmt: skip


def study_figure(points: list[Point], refs: dict[str, dict], path: Path) -> Path:
    """Mean success (all rows, filled; 3+ rows, hollow) against samples, distinct scenes and sample
    passes, log-scaled; the released checkpoint and the committed baselines as horizontal lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, (field, label) in zip(axes, [("samples", "training samples"), ("scenes", "distinct scenes"),
                                         ("sample_passes", "sample passes (epochs x samples)")]):  # fmt: skip
        shown = [p for p in points if getattr(p, field)]
        for p in shown:
            x = getattr(p, field)
            ax.scatter([x], [p.success], color="C0", zorder=3)
            ax.scatter([x], [p.success_3plus], facecolors="none", edgecolors="C0", zorder=3)
            ax.annotate(p.name, (x, p.success), fontsize=7, xytext=(3, 3), textcoords="offset points")
        if field == "sample_passes":
            for i, p in enumerate(q for q in points if len(q.curve) >= 2):
                xs = [s.sample_passes for s in p.curve]
                ax.plot(xs, [s.success for s in p.curve], marker=".", color=f"C{i + 4}", label=f"{p.name} (snapshots)")
                ax.plot(xs, [s.success_3plus for s in p.curve], linestyle="--", color=f"C{i + 4}", linewidth=0.8)
            ax.axvline(RELEASED_SAMPLE_PASSES, color="k", linestyle="-.", linewidth=0.8,
                       label="released budget (at most)")
        for name, s in refs.items():
            style = {"original": ("k", "-", "released"), "agnn": ("C3", ":", "committed A-GNN")}.get(
                name, ("0.6", "--", name))
            ax.axhline(s["success"], color=style[0], linestyle=style[1], linewidth=1, label=style[2])
        if shown:
            ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("closed-loop mean success (filled: all rows, hollow: 3+)")
    axes[0].set_ylim(0, 1)
    axes[-1].legend(fontsize=6.5, ncol=2, loc="upper left", bbox_to_anchor=(0.0, 0.88))  # below the released line
    fig.suptitle("Why the A-GNN as published falls short at this scale")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path


def weights_section(points: list[Point], variants_dir: Path, released: Path | None,
                    committed_model: Path | None) -> list[str]:  # fmt: skip
    """The footprint table and its finding (:mod:`multinav.reporting.gap_weights`): the released
    checkpoint, the committed A-GNN and every point's shipped A-GNN; nothing without the released file."""
    if released is None or not Path(released).is_file():
        return []
    ours = {}
    if committed_model is not None and Path(committed_model).is_file():
        ours["the committed A-GNN"] = footprint(state_dict_of(committed_model))
    for p in points:
        path = Path(variants_dir) / p.name / "models" / "agnn.pt"
        if path.is_file():
            ours[f"`{p.name}`"] = footprint(state_dict_of(path))
    theirs = footprint(state_dict_of(released))
    return ["## What the weights record of their training",
            footprint_table({"the released checkpoint": theirs, **ours}),
            f"- {footprint_finding(theirs, ours)}"]  # fmt: skip


DEPARTS_SD, DEPARTS_RATIO = 0.5, (0.5, 2.0)
"""A layer departs from the released checkpoint's memory where its median shift exceeds half a
running standard deviation, or its median variance ratio leaves 0.5-2."""


def _departs(layer: dict) -> bool:
    low, high = DEPARTS_RATIO
    return layer["median_shift"] > DEPARTS_SD or not low <= layer["median_ratio"] <= high


def batchnorm_section(records: dict[str, tuple[str, dict]]) -> list[str]:
    """Markdown: a table line per label set (``{name: (labels in words, record)}``, records of
    :func:`labels_batchnorm`), and a finding per set: the first layer that departs, or none; empty
    without any record."""
    if not records:
        return []
    lines = ["| label set | labels | samples drawn | layers with a live channel | largest median shift (layer) | "
             "median variance ratio over layers | layers that depart |", "|---|---|---:|---:|---|---|---:|"]
    found = []
    for name, (labels, record) in records.items():
        layers = [r for r in record["layers"] if "median_shift" in r]  # a layer with no live channel has none
        worst = max(layers, key=lambda r: r["median_shift"])
        ratios = [r["median_ratio"] for r in layers]
        departing = [r for r in layers if _departs(r)]
        lines.append(f"| `{name}` | {labels} | {record['samples']:,} | {len(layers)} | {worst['median_shift']:.2f} σ "
                     f"(`{worst['layer']}`) | {min(ratios):.2f}-{max(ratios):.2f} | {len(departing)} |")  # fmt: skip
        if departing:
            first = departing[0]
            found.append(f"`{name}` ({labels}): {len(departing)} of {len(layers)} layers depart; the first is "
                         f"`{first['layer']}`, median shift {first['median_shift']:.2f} σ, median variance ratio "
                         f"{first['median_ratio']:.2f}: the data differs from the released checkpoint's there, "
                         "and what comes before it does not.")  # fmt: skip
        else:
            found.append(f"`{name}` ({labels}): every layer's median shift stays within {worst['median_shift']:.2f} σ "
                         f"and its median variance ratio within {min(ratios):.2f}-{max(ratios):.2f}: no layer departs "
                         "from what the released checkpoint remembers of its training data.")  # fmt: skip
    dead = max(record.get("dead_variance", 0.0) for _, record in records.values())
    return ["## Where each point's data sits in the released checkpoint's BatchNorm layers",
            "Each label set's samples passed through the released weights, against the running means and "
            "variances its BatchNorm layers kept from the authors' training data (`reporting/gap_batchnorm.py`): "
            f"per layer the median over its live channels (a running variance above {dead:g}; the others "
            "saw a constant input, their weights decayed to zero) of the mean's shift in running standard deviations "
            f"and of the variance ratio. A layer departs beyond {DEPARTS_SD} σ or outside a ratio of "
            f"{DEPARTS_RATIO[0]}-{DEPARTS_RATIO[1]}.",
            "\n".join(lines), *[f"- {line}" for line in found]]  # fmt: skip


def write_study(variants_dir: Path, summary_dir: Path, out: Path, figure: Path,
                committed: CommittedRun | None = None, metrics_dir: Path | None = None,
                released: Path | None = None, committed_model: Path | None = None,
                test_scenarios: Path | None = None, shift_scenarios: int = 0) -> str:  # fmt: skip
    """The study's markdown at ``out`` and its figure at ``figure``; returns the markdown. Points
    evaluated on part of the rows get a section of their own, read against the committed run's
    per-row metrics in ``metrics_dir`` (default: ``summary_dir``'s sibling ``metrics``). With the
    ``released`` weights file, a section reads what the weights record of their training; with the
    ``test_scenarios`` and ``shift_scenarios`` > 0, one reads where the students of the released
    checkpoint err (:mod:`multinav.reporting.gap_shift`)."""
    everything, refs = study_points(variants_dir), references(summary_dir)
    points, partial = [p for p in everything if not p.partial], [p for p in everything if p.partial]
    metrics_dir = Path(metrics_dir) if metrics_dir is not None else Path(summary_dir).parent / "metrics"
    text = "\n\n".join([
        "# Why the A-GNN as published falls short at this scale",
        "Generated by the `study` stage from the committed variants of the paper's A-GNN as published "
        "(`reports/variants/*/`, with `training.json` where the variant kept its training record; – is "
        "unknown) and the committed run's summaries. Success is the mean of "
        "`success_to_goal` over the test rows evaluated (all rows; 3+: the rows with three or more vehicles). "
        "The paper's claim, point by point: the rows with 3+ vehicles where it beats every baseline of the "
        "committed run (a tie is no win; the paper's A-GNN wins all 15).",
        f"![success against samples, scenes and sample passes]({os.path.relpath(figure, out.parent)})",
        study_table(points, refs, metrics_dir),
        *([f"## Success along a training\n\n{table}"] if (table := curve_table(everything)) else []),
        "## What the points show" if points else "No study point is committed yet.",
        *[f"- {line}" for line in comparisons(points, refs, committed)],
        *([f"## On part of the test rows\n\nPoints trained and evaluated on some combinations only (their "
           f"curve above is over those rows), beside the committed run's controllers on the same rows.\n\n{table}"]
          if (table := partial_table(partial, metrics_dir)) else []),
        *[f"- {line}" for line in partial_findings(everything, metrics_dir)],
        *[f"- {line}" for line in equal_budget_volume_findings(partial)],
        *weights_section(everything, variants_dir, released, committed_model),
        *batchnorm_section({p.name: (p.labels, p.batchnorm) for p in everything if p.batchnorm}),
        *shift_section(variants_dir, test_scenarios, shift_scenarios),
    ]) + "\n"  # fmt: skip
    study_figure(points, refs, figure)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return text
