"""What the training-gap study's points show: each comparison a pair of points allows, in words,
with its numbers computed from them. A difference below :data:`SEED_SD` separates nothing."""

from __future__ import annotations

import math

import numpy as np

from multinav.reporting.gap_points import (
    BASELINES,
    RELEASED_SAMPLE_PASSES,
    CommittedRun,
    Point,
    Snapshot,
    count,
    released_targets,
    row_references,
    teacher_driven,
)

SEED_SD = 0.017
"""Two seeds of the committed A-GNN differ by this much in mean success (the sweep of train.seed):
a difference below it separates nothing."""

def _verdict(delta: float, same: str) -> str:
    """``same`` for a difference below :data:`SEED_SD` (no separation), else the change itself."""
    return same if abs(delta) < SEED_SD else f"a change of {delta:+.3f}"


def _against(b, a) -> str:
    """``b``'s mean success (and on the 3+ rows) against ``a``'s: points or summaries alike."""
    get = (lambda x, k: x[k]) if isinstance(a, dict) else getattr
    return (f"{b.success:.3f} (3+ rows {b.success_3plus:.3f}) against {get(a, 'success'):.3f} "
            f"({get(a, 'success_3plus'):.3f})")  # fmt: skip


def _passes_at_least(point: Point) -> int:
    """A point's sample passes: its training record's, else its last snapshot's (a lower bound), else 0."""
    return point.sample_passes or (point.curve[-1].sample_passes if point.curve else 0)


def _passes(point: Point) -> str:
    """A point's sample passes in words, "at least" those of its last snapshot where it kept no record."""
    if point.sample_passes or not point.curve:
        return count(point.sample_passes)
    return f"at least {count(point.curve[-1].sample_passes)} (its last snapshot)"


def _schedule_change(a: Point, b: Point) -> str:
    """The schedule keys in which ``b`` differs from ``a``, as "`key` old → new", in key order."""
    ours, theirs = dict(a.schedule), dict(b.schedule)
    return ", ".join(f"`{k}` {ours.get(k)} → {theirs.get(k)}" for k in sorted(set(ours) | set(theirs))
                     if ours.get(k) != theirs.get(k))  # fmt: skip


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
            keys = _schedule_change(a, b)
            delta = b.success - a.success
            verdict = _verdict(delta, "within seed noise: the schedule does not separate here")
            found.append(f"On the same {count(a.scenes)} scenes and labels ({a.labels}), the schedule of `{b.name}` "
                         f"({keys}; {b.epochs or '–'} epochs, {_passes(b)} sample passes) gives mean "
                         f"success {_against(b, a)} for `{a.name}` ({a.epochs or '–'} epochs, "
                         f"{_passes(a)}): {verdict}.")  # fmt: skip
    return found


def continued_from(b: Point, a: Point) -> bool:
    """Whether ``b`` started from ``a``'s shipped weights (``models/agnn.pt`` of ``a``'s folder) on the same labels."""
    return b.start.endswith(f"/{a.name}/models/agnn.pt") and (a.labels, a.scenes) == (b.labels, b.scenes)


def continuation_findings(points: list[Point]) -> list[str]:
    """Points trained on from another point's weights with another schedule (a lower learning rate,
    say): what the continuation changed in the best validation loss and in success, with the sample
    passes of both (the first's up to the best epoch its weights are from)."""
    found = []
    for a in points:
        for b in points:
            if not continued_from(b, a):
                continue
            keys = _schedule_change(a, b)
            losses = [min((s.val_loss for s in p.curve if s.val_loss is not None), default=None) for p in (a, b)]
            loss = (f" lowers the best snapshot validation loss from {losses[0]:.4f} to {losses[1]:.4f} and"
                    if None not in losses else "")
            total = (a.passes_to_best or _passes_at_least(a)) + _passes_at_least(b)
            verdict = _verdict(b.success - a.success, "within seed noise: the lower loss does not drive better")
            found.append(f"Training `{a.name}` on from its own weights ({keys}; `{b.name}`, {_passes(b)} more "
                         f"sample passes, {count(total)} in all){loss} gives mean success {_against(b, a)}: "
                         f"{verdict}.")  # fmt: skip
    return found


def _volume_pair(a: Point, b: Point) -> bool:
    """Whether ``b`` differs from ``a`` in volume alone: the same labels, kept states and start, a
    schedule that agrees but for ``max_epochs``, and at least twice the scenes."""
    if (a.labels, a.keep_every, a.start) != (b.labels, b.keep_every, b.start) or not a.scenes or not b.scenes \
            or b.scenes < 2 * a.scenes:
        return False  # fmt: skip
    ours, theirs = dict(a.schedule), dict(b.schedule)
    ours.pop("max_epochs", None), theirs.pop("max_epochs", None)
    return ours == theirs


def volume_findings(points: list[Point]) -> list[str]:
    """Pairs on the same labels, kept states and start whose schedules agree but for ``max_epochs``,
    the second with at least twice the scenes (and so the samples): what the volume gives, at the
    same schedule or, where ``max_epochs`` differs, at the budget each reached."""
    found = []
    for a in points:
        for b in points:
            if not _volume_pair(a, b):
                continue
            ours, theirs = dict(a.schedule), dict(b.schedule)
            under = ("the same schedule" if ours == theirs else
                     f"the same schedule but `max_epochs` ({ours.get('max_epochs')} → {theirs.get('max_epochs')})")
            delta = b.success - a.success
            verdict = _verdict(delta, "within seed noise: volume does not separate over this range")
            found.append(f"Under {under}, {b.scenes / a.scenes:.0f}x the scenes from {a.labels} (`{b.name}`: "
                         f"{count(b.scenes)} scenes, {count(b.samples)} samples, {_passes(b)} sample passes in "
                         f"{b.epochs or '–'} epochs) gives mean success {_against(b, a)} for `{a.name}` "
                         f"({count(a.scenes)} scenes, {count(a.samples)} samples, {_passes(a)} sample passes in "
                         f"{a.epochs or '–'} epochs): {verdict}.")  # fmt: skip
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
                     f"{count(first.sample_passes)} to {count(last.sample_passes)} sample passes"
                     + ("" if p.start == "scratch" else f" counted from its starting weights, {p.start}") + ", "
                     f"{last.sample_passes / RELEASED_SAMPLE_PASSES:.1%} of the released checkpoint's budget of "
                     f"at most {count(RELEASED_SAMPLE_PASSES)}), mean success goes from {first.success:.3f} to "
                     f"{last.success:.3f}, with its peak {peak.success:.3f} at epoch {peak.epoch}: {verdict}.")
    return found


def comparisons(points: list[Point], refs: dict[str, dict], committed: CommittedRun | None = None) -> list[str]:
    """Sentences that the points support, each with its numbers: pairs at (about) equal samples that
    differ in distinct scenes, pairs that differ in volume (:func:`volume_findings`, and at equal sample
    passes :func:`equal_budget_volume_findings`) or schedule (:func:`schedule_findings`), continuations
    of a point from its own weights (:func:`continuation_findings`), pairs on the same scenes that
    differ in who drove the states, a teacher point trained like the ``committed`` run's A-GNN against
    that model, and where the best point stands between the baselines and the released checkpoint. A
    difference below :data:`SEED_SD` is called what it is: no separation. Points evaluated on part of
    the rows are left to :func:`partial_findings`."""
    points = [p for p in points if not p.partial]
    found = []
    for a in points:
        for b in points:
            if (a.labels == b.labels and a.start == b.start and a.samples and b.samples and a.scenes and b.scenes
                    and abs(a.samples - b.samples) <= 0.1 * a.samples and b.scenes >= 3 * a.scenes):  # fmt: skip
                delta = b.success - a.success
                verdict = _verdict(delta, "within seed noise: distinct scenes do not separate at this budget")
                found.append(f"At about {count(a.samples)} samples from {a.labels}, {b.scenes / a.scenes:.0f}x the "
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
                             f"{count(b.scenes)} scenes, {count(b.samples)} samples) reaches "
                             f"{_against(b, a)} for `{a.name}` ({a.labels}, {count(a.scenes)} scenes): {verdict}. "
                             "The two also differ in who drove the states (the teacher, or the expert), so this "
                             "pair alone does not tell scenes from state distribution apart.")  # fmt: skip
    for a in points:
        for b in points:
            if (released_targets(a) and released_targets(b) and teacher_driven(b) and not teacher_driven(a)
                    and a.scenes == b.scenes and a.keep_every == b.keep_every and a.start == b.start):  # fmt: skip
                delta = b.success - a.success
                verdict = _verdict(delta, "within seed noise: who drove the states does not matter here")
                found.append(f"On the same {count(a.scenes)} scenes with the released checkpoint's controls as "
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
                found.append(f"On the committed run's {count(committed.scenes)} scenes with its schedule, the "
                             f"released checkpoint's own rollouts as labels (`{b.name}`) give mean success "
                             f"{_against(b, ours)} for the committed A-GNN on the expert's labels: "
                             f"{verdict}.")  # fmt: skip
    found.extend(schedule_findings(points))
    found.extend(continuation_findings(points))
    found.extend(volume_findings(points))
    found.extend(equal_budget_volume_findings(points))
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


def _rows(rows: tuple[str, ...]) -> str:
    return ", ".join(f"`{r}`" for r in rows)


def budget_projection(curve: tuple[Snapshot, ...], target: float) -> tuple[float, float] | None:
    """``(rise per doubling, sample passes)``: the slope of a least-squares line of success against
    log2 of the sample passes through the snapshots, and the passes at which that line reaches
    ``target``; None for fewer than three snapshots or a line that does not rise."""
    if len(curve) < 3:
        return None
    slope, intercept = np.polyfit(np.log2([s.sample_passes for s in curve]), [s.success for s in curve], 1)
    return (float(slope), float(2 ** ((target - intercept) / slope))) if slope > 0 else None


def _along(p: Point) -> str:
    """How a point's success moved along its snapshots, in a sentence."""
    first, last = p.curve[0], p.curve[-1]
    peak = max(p.curve, key=lambda s: s.success)
    moved = ("within seed noise, it does not move with budget over this range" if peak.success - first.success < SEED_SD
             else f"a rise of {peak.success - first.success:+.3f}")
    return (f" Along its training ({len(p.curve)} snapshots, epochs {first.epoch}-{last.epoch}, "
            f"{count(first.sample_passes)} to {count(last.sample_passes)} sample passes, up to "
            f"{last.sample_passes / RELEASED_SAMPLE_PASSES:.1%} of the released checkpoint's budget) success goes "
            f"from {first.success:.3f} to {last.success:.3f}, its peak {peak.success:.3f} at epoch {peak.epoch}: "
            f"{moved}.")  # fmt: skip


def _projected(p: Point, target: float) -> str:
    """Where the line of :func:`budget_projection` reaches ``target``, and at this training's own rate
    how long that takes; empty where it does not rise."""
    projection = budget_projection(p.curve, target)
    if projection is None:
        return ""
    slope, passes = projection
    line = f" A least-squares line through the snapshots rises {slope:+.3f} per doubling of the sample passes"
    if passes > 10 * RELEASED_SAMPLE_PASSES:
        doublings = math.log2(passes / p.curve[-1].sample_passes)
        return (line + f": at that rate {target:.3f} lies {doublings:.1f} doublings past its last snapshot, beyond ten "
                "times the released checkpoint's budget; more of this training does not close the gap.")  # fmt: skip
    line += (f" and reaches {target:.3f} at about {count(passes)} ({passes / RELEASED_SAMPLE_PASSES:.0%} of the "
             "released budget)")  # fmt: skip
    if p.seconds and p.sample_passes:
        line += f", {passes * p.seconds / p.sample_passes / 3600:.0f} h at this training's own rate"
    return line + ": an extrapolation, not a measurement."


def partial_findings(points: list[Point], metrics_dir) -> list[str]:
    """For every point evaluated on part of the test rows: its mean success there against the
    committed run's controllers on the same rows (``metrics_dir``'s per-row metrics), how it moved
    along its training, and where the trend of its snapshots would reach the released checkpoint."""
    found = []
    for p in (q for q in points if q.partial):
        refs = row_references(metrics_dir, p.rows)
        against = "; ".join(f"{label} {refs[name]:.3f}" for name, label in
                            (("original", "the released checkpoint"), ("agnn", "the committed A-GNN")) if name in refs)
        line = (f"On the rows {_rows(p.rows)} alone, `{p.name}` ({p.labels}, trained on {_rows(p.trained_on)} only: "
                f"{count(p.samples)} samples from {count(p.scenes)} scenes, {_passes(p)} sample passes in "
                f"{p.epochs or '–'} epochs) reaches mean success {p.success:.3f}"
                + (f" (on the same rows: {against})" if against else "") + ".")  # fmt: skip
        others = {q.name: on for q in points if not q.partial and (on := q.success_on(p.rows)) is not None}
        if len(others) == 1:
            (name, success), = others.items()
            line += f" The point trained on every combination, `{name}`, reaches {success:.3f} there."
        elif others:
            low, high = min(others, key=others.get), max(others, key=others.get)
            line += (f" The points trained on every combination reach {others[low]:.3f} (`{low}`) to "
                     f"{others[high]:.3f} (`{high}`) there.")  # fmt: skip
        line += "".join(_at_equal_passes_on(p, q) for q in points if not q.partial)
        if len(p.curve) >= 2:
            line += _along(p)
        if "original" in refs:
            best = max([p.success, *(s.success for s in p.curve)])
            gap = refs["original"] - best
            if gap < SEED_SD:
                line += " Its best stays within seed noise of the released checkpoint on these rows."
            else:
                line += (f" Its best stays {gap:.3f} below the released checkpoint on these rows"
                         + (f", {best - refs['agnn']:+.3f} from the committed A-GNN." if "agnn" in refs else ".")
                         + _projected(p, refs["original"]))  # fmt: skip
        found.append(line)
    return found


def _nearest(curve: tuple[Snapshot, ...], passes: float) -> Snapshot | None:
    """The snapshot of ``curve`` nearest ``passes`` sample passes (in ratio), if within a quarter of them."""
    near = min(curve, key=lambda r: abs(math.log(r.sample_passes / passes)))
    return near if abs(math.log(near.sample_passes / passes)) <= math.log(1.25) else None


def _at_equal_passes_on(p: Point, q: Point) -> str:
    """``q``, trained on ``p``'s combinations and others, against ``p`` on ``p``'s rows at equal
    sample passes over the samples of ``p``'s combinations (``q``'s passes times their share of its
    samples): each of ``q``'s snapshots beside ``p``'s nearest, within a quarter, and whether the
    other combinations cost success beyond those passes (the last pair). Empty where ``q``'s
    snapshots kept no per-row success or it did not train on all of ``p``'s combinations, from as
    many scenes of them (within 1 %: otherwise scenes, not the other combinations, could tell them apart)."""
    share = q.share_from(p.trained_on)
    if share is None or share == 1 or not p.curve:
        return ""
    if abs(q.runs_on(p.trained_on) - sum(p.trajectories)) > 0.01 * sum(p.trajectories):
        return ""
    pairs = []
    for s in q.curve:
        on, passes = s.success_on(p.rows), s.sample_passes * share
        near = _nearest(p.curve, passes)
        if on is not None and near is not None:
            pairs.append((on, passes, near))
    if not pairs:
        return ""
    on, _, near = pairs[-1]
    verdict = "at the last pair, " + _verdict(on - near.success, "within seed noise: by then the other "
                                              "combinations cost nothing beyond the passes they take from these")
    if on - near.success <= -SEED_SD:
        verdict += ": at equal passes over these samples, training on the others as well costs success here"
    lag = max((n.success - o for o, _, n in pairs[:-1]), default=0.0)
    if lag >= SEED_SD:
        verdict += f"; before it, `{q.name}` lagged by up to {lag:.3f}"
    return (f" At equal sample passes over the samples of these combinations (`{q.name}` draws {share:.1%} of its "
            f"samples from them), `{q.name}` reaches "
            + "; ".join(f"{o:.3f} against {n.success:.3f} at {count(x)} / {count(n.sample_passes)}"
                        for o, x, n in pairs) + f" for `{p.name}`: {verdict}.")  # fmt: skip


def equal_budget_volume_findings(points: list[Point]) -> list[str]:
    """Pairs of points with snapshots on the same rows (all, or the same part), labels, kept states
    and start whose schedules agree but for ``max_epochs``, the second with at least twice the
    scenes: their success at equal sample passes (each snapshot of the second beside the first's
    nearest, within a quarter), and the second's best within the first's whole budget against the
    first's best over all of it."""
    found = []
    for a in (p for p in points if p.curve):
        for b in (q for q in points if q.curve):
            if a.rows != b.rows or not _volume_pair(a, b):
                continue
            pairs = []
            for s in b.curve:
                if (near := _nearest(a.curve, s.sample_passes)) is not None:
                    pairs.append(f"{s.success:.3f} against {near.success:.3f} at {count(s.sample_passes)} / "
                                 f"{count(near.sample_passes)}")
            budget = a.curve[-1].sample_passes
            within = [s.success for s in b.curve if s.sample_passes <= 1.25 * budget]
            best_a = max(s.success for s in a.curve)
            where = f"On the rows {_rows(a.rows)}" if a.rows else "On all rows"
            line = (f"{where}, under the same labels and schedule, {b.scenes / a.scenes:.1f}x "
                    f"the scenes (`{b.name}`: {count(b.scenes)} scenes, {count(b.samples)} samples) against "
                    f"`{a.name}` ({count(a.scenes)} scenes, {count(a.samples)} samples)")  # fmt: skip
            if pairs:
                line += f": at equal sample passes, success {'; '.join(pairs)}"
            if within:
                delta = max(within) - best_a
                line += (f". Within `{a.name}`'s budget of {count(budget)} passes, `{b.name}`'s best is "
                         f"{max(within):.3f} against {best_a:.3f}, the best of `{a.name}` over all of it: "
                         + _verdict(delta, "within seed noise: volume does not separate here"))  # fmt: skip
            found.append(line + ".")
    return found
