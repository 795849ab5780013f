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
from them.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from multinav.params import combination_grid

BASELINES = ("gain", "transformer", "edgeconv", "mlp")
SEED_SD = 0.017
"""Two seeds of the committed A-GNN differ by this much in mean success (the sweep of train.seed):
a difference below it separates nothing."""
RELEASED_SAMPLE_PASSES = 66_056 * 4_096
"""The released checkpoint's training budget, at most: its BatchNorm counter (66,056 batches)
times the original's batch of 4,096 (ORIGINAL_IMPLEMENTATION.md section 5.3)."""


@dataclass(frozen=True)
class Snapshot:
    """One evaluated snapshot of a point's training (the ``curve`` stage's entry)."""

    epoch: int
    sample_passes: int
    val_loss: float | None
    success: float
    success_3plus: float | None


@dataclass(frozen=True)
class Point:
    name: str
    labels: str
    samples: int | None
    scenes: int | None
    keep_every: int
    sample_passes: int | None
    epochs: int | None
    seconds: float | None
    success: float
    success_3plus: float
    collisions_per_m: float
    start: str
    per_row: int
    """Test scenarios per combination evaluated."""
    schedule: tuple
    """The ``train`` block but for the targets and the starting weights, as sorted items."""
    curve: tuple[Snapshot, ...] = ()
    """Its evaluated snapshots in epoch order; empty when the training kept none."""


@dataclass(frozen=True)
class CommittedRun:
    """What the committed run's A-GNN was trained on and how: its scenes, kept states and schedule."""

    scenes: int
    keep_every: int
    schedule: tuple


def schedule_of(train: dict) -> tuple:
    """The training schedule a point shares with another: the ``train`` block without the targets
    (``teacher``), the starting weights (``init``) and what keeps snapshots."""
    return tuple(sorted((k, v) for k, v in train.items() if k not in ("teacher", "init", "snapshot_every")))


def label_source(params: dict) -> str:
    """The labels in words: who drove the runs and whose controls are the targets."""
    expert = params["expert"]
    if expert["solver"] == "policy":
        who = "released checkpoint" if expert.get("policy", "original") == "original" else f"`{expert['policy']}`"
        source = f"teacher ({who}) rollouts"
    else:
        source = f"`{expert['solver']}` expert"
    if params["train"].get("teacher", "expert") != "expert":
        source += ", released checkpoint's controls as targets"
    return source


def is_published_agnn(params: dict) -> bool:
    """The paper's A-GNN as published: no per-architecture option and no mined samples."""
    return not (params.get("architectures") or {}).get("agnn") and not (params.get("mine") or {}).get("enabled")


def budget_curve(folder: Path) -> tuple[Snapshot, ...]:
    """The A-GNN's evaluated snapshots in a variant's ``metrics/curve/agnn.json``, by epoch."""
    path = Path(folder) / "metrics" / "curve" / "agnn.json"
    if not path.is_file():
        return ()
    entries = json.loads(path.read_text()).values()
    return tuple(sorted((Snapshot(epoch=e["epoch"], sample_passes=e["sample_passes"], val_loss=e.get("val_loss"),
                                  success=e["success"], success_3plus=e.get("success_3plus"))
                         for e in entries), key=lambda s: s.epoch))  # fmt: skip


def study_points(variants_dir: Path) -> list[Point]:
    """Every committed variant of the paper's A-GNN as published, by sample passes. A variant with
    a training record (``training.json``, ``multinav variant --models --labels``) gives its samples,
    scenes and budget; one without gives the scenes its params draw, the rest unknown."""
    points = []
    for summary_file in sorted(Path(variants_dir).glob("*/summary/agnn.json")):
        folder = summary_file.parent.parent
        params = yaml.safe_load((folder / "params.yaml").read_text())
        if not is_published_agnn(params):
            continue
        record = folder / "training.json"
        budget = json.loads(record.read_text()) if record.is_file() else {}
        run, labels = budget.get("architectures", {}).get("agnn", {}), budget.get("labels", {})
        summary = json.loads(summary_file.read_text())
        scenes = labels.get("trajectories") or sum(c["scenarios"] for c in combination_grid(params["sample"]["train"]))
        points.append(Point(
            name=folder.name, labels=label_source(params), samples=labels.get("samples"), scenes=scenes,
            keep_every=params["label"].get("keep_every", 1),
            sample_passes=run.get("sample_passes"), epochs=run.get("epochs"), seconds=run.get("seconds"),
            success=summary["success"], success_3plus=summary["success_3plus"],
            collisions_per_m=summary["collisions_per_m"], start=params["train"].get("init") or "scratch",
            per_row=(params["evaluate"].get("scenarios_per_combination")
                     or min(c["scenarios"] for c in combination_grid(params["sample"]["test"]))),
            schedule=schedule_of(params["train"]), curve=budget_curve(folder),
        ))  # fmt: skip
    return sorted(points, key=lambda p: (p.sample_passes or 0, p.name))


def released_targets(point: Point) -> bool:
    """Whether the point's targets are the released checkpoint's controls (its rollouts or its
    controls at the expert's states)."""
    return "released checkpoint" in point.labels


def teacher_driven(point: Point) -> bool:
    """Whether a controller drove the point's states (``expert.solver: policy``), not the MPC expert."""
    return "rollouts" in point.labels


def references(summary_dir: Path) -> dict[str, dict]:
    """The committed run's summaries of the released checkpoint, its A-GNN and the baselines."""
    found = {}
    for name in ("original", "agnn", *BASELINES):
        path = Path(summary_dir) / f"{name}.json"
        if path.is_file():
            found[name] = json.loads(path.read_text())
    return found


def _verdict(delta: float, same: str) -> str:
    """``same`` for a difference below :data:`SEED_SD` (no separation), else the change itself."""
    return same if abs(delta) < SEED_SD else f"a change of {delta:+.3f}"


def _against(b, a) -> str:
    """``b``'s mean success (and on the 3+ rows) against ``a``'s: points or summaries alike."""
    get = (lambda x, k: x[k]) if isinstance(a, dict) else getattr
    return (f"{b.success:.3f} (3+ rows {b.success_3plus:.3f}) against {get(a, 'success'):.3f} "
            f"({get(a, 'success_3plus'):.3f})")  # fmt: skip


def _count(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value / 1e6:.2f} M" if value >= 1e6 else f"{value:,.0f}"


def study_table(points: list[Point], refs: dict[str, dict]) -> str:
    """Markdown: a line per point, then the committed run's lines for reference."""
    lines = ["| point | labels | samples | scenes | kept | start | sample passes | epochs | training time | "
             "test scenes per row | success | success 3+ | collisions per m |",
             "|---|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for p in points:
        time = "–" if p.seconds is None else f"{p.seconds / 60:.0f} min"
        kept = "all" if p.keep_every == 1 else f"1/{p.keep_every}"
        lines.append(f"| `{p.name}` | {p.labels} | {_count(p.samples)} | {_count(p.scenes)} | {kept} | {p.start} | "
                     f"{_count(p.sample_passes)} | {p.epochs or '–'} | {time} | {p.per_row} | {p.success:.3f} | "
                     f"{p.success_3plus:.3f} | {p.collisions_per_m:.2e} |")  # fmt: skip
    for name, s in refs.items():
        label = {"original": "released checkpoint", "agnn": "committed A-GNN (expert labels)"}.get(name, name)
        lines.append(f"| {label} (committed run) | | | | | | | | | | {s['success']:.3f} | {s['success_3plus']:.3f} | "
                     f"{s['collisions_per_m']:.2e} |")  # fmt: skip
    return "\n".join(lines)


def curve_table(points: list[Point]) -> str:
    """Markdown: a line per evaluated snapshot of every point that kept some; empty without any."""
    lines = []
    for p in points:
        for s in p.curve:
            loss = "–" if s.val_loss is None else f"{s.val_loss:.4f}"
            plus = "–" if s.success_3plus is None else f"{s.success_3plus:.3f}"
            lines.append(f"| `{p.name}` | {s.epoch} | {_count(s.sample_passes)} | "
                         f"{s.sample_passes / RELEASED_SAMPLE_PASSES:.1%} | {loss} | {s.success:.3f} | {plus} |")
    if not lines:
        return ""
    return "\n".join(["| point | epoch | sample passes | of the released budget | validation loss | success | "
                      "success 3+ |", "|---|---:|---:|---:|---:|---:|---:|", *lines])  # fmt: skip


def _passes_at_least(point: Point) -> int:
    """A point's sample passes: its training record's, else its last snapshot's (a lower bound), else 0."""
    return point.sample_passes or (point.curve[-1].sample_passes if point.curve else 0)


def _passes(point: Point) -> str:
    """A point's sample passes in words, "at least" those of its last snapshot where it kept no record."""
    if point.sample_passes or not point.curve:
        return _count(point.sample_passes)
    return f"at least {_count(point.curve[-1].sample_passes)} (its last snapshot)"


def schedule_findings(points: list[Point]) -> list[str]:
    """Pairs on the same labels, scenes and kept states from the same start that differ only in
    the training schedule: what the other schedule gives, with the keys that differ. A point
    without a training record (its sample count unknown) pairs on its scenes and kept states."""
    found = []
    for i, a in enumerate(points):
        for b in points[i + 1:]:
            same_samples = None in (a.samples, b.samples) or a.samples == b.samples  # unknown: its scenes tell
            if (a.labels, a.scenes, a.keep_every, a.start) != (b.labels, b.scenes, b.keep_every, b.start) \
                    or not same_samples or a.schedule == b.schedule:
                continue  # fmt: skip
            if _passes_at_least(b) < _passes_at_least(a):
                a, b = b, a
            ours, theirs = dict(a.schedule), dict(b.schedule)
            keys = ", ".join(f"`{k}` {ours.get(k)} → {theirs.get(k)}" for k in sorted(set(ours) | set(theirs))
                             if ours.get(k) != theirs.get(k))  # fmt: skip
            delta = b.success - a.success
            verdict = _verdict(delta, "within seed noise: the schedule does not separate here")
            found.append(f"On the same {_count(a.scenes)} scenes and labels ({a.labels}), the schedule of `{b.name}` "
                         f"({keys}; {b.epochs or '–'} epochs, {_passes(b)} sample passes) gives mean "
                         f"success {_against(b, a)} for `{a.name}` ({a.epochs or '–'} epochs, "
                         f"{_passes(a)}): {verdict}.")  # fmt: skip
    return found


def curve_findings(points: list[Point]) -> list[str]:
    """For every point with two or more snapshots: how its success moved along the training, and
    how far the training got toward the released checkpoint's budget."""
    found = []
    for p in points:
        if len(p.curve) < 2:
            continue
        first, last = p.curve[0], p.curve[-1]
        peak = max(p.curve, key=lambda s: s.success)
        moved = peak.success - first.success
        verdict = ("within seed noise: success does not move with budget over this range" if moved < SEED_SD
                   else f"a rise of {moved:+.3f} to its peak (two seeds differ by {SEED_SD})")
        found.append(f"Along `{p.name}`'s training ({len(p.curve)} snapshots, epochs {first.epoch}-{last.epoch}, "
                     f"{_count(first.sample_passes)} to {_count(last.sample_passes)} sample passes, "
                     f"{last.sample_passes / RELEASED_SAMPLE_PASSES:.1%} of the released checkpoint's budget of "
                     f"at most {_count(RELEASED_SAMPLE_PASSES)}), mean success goes from {first.success:.3f} to "
                     f"{last.success:.3f}, with its peak {peak.success:.3f} at epoch {peak.epoch}: {verdict}.")
    return found


def comparisons(points: list[Point], refs: dict[str, dict], committed: CommittedRun | None = None) -> list[str]:
    """Sentences that the points support, each with its numbers: pairs at (about) equal samples
    that differ in distinct scenes, pairs on the same scenes that differ in who drove the states,
    a teacher point trained like the ``committed`` run's A-GNN against that model, and where the
    best point stands between the baselines and the released checkpoint. A difference below
    :data:`SEED_SD` is called what it is: no separation."""
    found = []
    for a in points:
        for b in points:
            if (a.labels == b.labels and a.start == b.start and a.samples and b.samples and a.scenes and b.scenes
                    and abs(a.samples - b.samples) <= 0.1 * a.samples and b.scenes >= 3 * a.scenes):  # fmt: skip
                delta = b.success - a.success
                verdict = _verdict(delta, "within seed noise: distinct scenes do not separate at this budget")
                found.append(f"At about {_count(a.samples)} samples from {a.labels}, {b.scenes / a.scenes:.0f}x the "
                             f"distinct scenes (`{b.name}` against `{a.name}`) gives mean success {b.success:.3f} "
                             f"against {a.success:.3f} (3+ rows {b.success_3plus:.3f} against {a.success_3plus:.3f}): "
                             f"{verdict}.")  # fmt: skip
    for a in points:
        for b in points:
            if (a is not b and released_targets(a) and released_targets(b) and a.labels != b.labels
                    and a.scenes and b.scenes and b.scenes >= 3 * a.scenes and a.start == b.start):  # fmt: skip
                delta = b.success - a.success
                verdict = _verdict(delta, "within seed noise")
                found.append(f"With the released checkpoint's controls as targets in both, `{b.name}` ({b.labels}, "
                             f"{_count(b.scenes)} scenes, {_count(b.samples)} samples) reaches "
                             f"{_against(b, a)} for `{a.name}` ({a.labels}, {_count(a.scenes)} scenes): {verdict}. "
                             "The two also differ in who drove the states (the teacher, or the expert), so this "
                             "pair alone does not tell scenes from state distribution apart.")  # fmt: skip
    for a in points:
        for b in points:
            if (released_targets(a) and released_targets(b) and teacher_driven(b) and not teacher_driven(a)
                    and a.scenes == b.scenes and a.keep_every == b.keep_every and a.start == b.start):  # fmt: skip
                delta = b.success - a.success
                verdict = _verdict(delta, "within seed noise: who drove the states does not matter here")
                found.append(f"On the same {_count(a.scenes)} scenes with the released checkpoint's controls as "
                             f"targets in both, the states the teacher drove itself (`{b.name}`) give mean success "
                             f"{_against(b, a)} for the states the expert drove (`{a.name}`): {verdict}. "
                             "The pair differs in the state distribution alone.")  # fmt: skip
    if committed is not None and "agnn" in refs:
        ours = refs["agnn"]
        for b in points:
            if (released_targets(b) and teacher_driven(b) and b.start == "scratch" and b.scenes == committed.scenes
                    and b.keep_every == committed.keep_every and b.schedule == committed.schedule):  # fmt: skip
                delta = b.success - ours["success"]
                verdict = _verdict(delta, "within seed noise: at this volume and budget the training reaches the "
                                   "same level whichever labels it imitates, the released function's own among "
                                   "them: the gap is not in the labels but in the training, its volume, budget "
                                   "or recipe")
                found.append(f"On the committed run's {_count(committed.scenes)} scenes with its schedule, the "
                             f"released checkpoint's own rollouts as labels (`{b.name}`) give mean success "
                             f"{_against(b, ours)} for the committed A-GNN on the expert's labels: "
                             f"{verdict}.")  # fmt: skip
    found.extend(schedule_findings(points))
    found.extend(curve_findings(points))
    if points and "original" in refs:
        best = max(points, key=lambda p: p.success)
        baselines = [refs[b]["success"] for b in BASELINES if b in refs]
        released = refs["original"]["success"]
        where = ("on the baselines' level" if baselines and best.success <= max(baselines) + SEED_SD
                 else "above every baseline")
        found.append(f"The best point, `{best.name}`, reaches {best.success:.3f}, {where}"
                     + (f" (the best baseline {max(baselines):.3f})" if baselines else "")
                     + f"; the released checkpoint drives at {released:.3f}.")  # fmt: skip
    return found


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
    axes[-1].legend(fontsize=7, loc="lower right")
    fig.suptitle("Why the A-GNN as published falls short at this scale")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path


def write_study(variants_dir: Path, summary_dir: Path, out: Path, figure: Path,
                committed: CommittedRun | None = None) -> str:  # fmt: skip
    """The study's markdown at ``out`` and its figure at ``figure``; returns the markdown."""
    points, refs = study_points(variants_dir), references(summary_dir)
    text = "\n\n".join([
        "# Why the A-GNN as published falls short at this scale",
        "Generated by the `study` stage from the committed variants of the paper's A-GNN as published "
        "(`reports/variants/*/`, with `training.json` where the variant kept its training record; – is "
        "unknown) and the committed run's summaries. Success is the mean of "
        "`success_to_goal` over the test rows evaluated (all rows; 3+: the rows with three or more vehicles).",
        f"![success against samples, scenes and sample passes]({os.path.relpath(figure, out.parent)})",
        study_table(points, refs),
        *([f"## Success along a training\n\n{table}"] if (table := curve_table(points)) else []),
        "## What the points show" if points else "No study point is committed yet.",
        *[f"- {line}" for line in comparisons(points, refs, committed)],
    ]) + "\n"  # fmt: skip
    study_figure(points, refs, figure)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return text
