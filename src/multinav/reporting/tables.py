"""Markdown tables: our metrics beside the paper's, row by row.

Each cell reads ``ours / paper``; a dash marks a value that does not exist (no collision is
possible with one vehicle and no obstacle) or was not measured. In every row the best of *our*
models is in bold (none where all of them tie). Rows the paper's training mix never contained carry an asterisk.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from multinav.evaluation.metrics import headline
from multinav.reporting.paper import DISPLAY, is_unseen, paper_results
from multinav.world.combinations import combination_counts, combination_order

Metrics = Mapping[str, Mapping[str, Mapping[str, float | None]]]  # arch -> combination -> metric -> value


def _fmt(value: float | None, metric: str) -> str:
    if value is None:
        return "–"
    if metric == "collision_rate":
        return f"{value:.2e}"
    return f"{value:.3f}"


def _row_label(key: str) -> str:
    v, o = combination_counts(key)
    star = "*" if is_unseen(key) else ""
    return f"{v}{star} | {o}{star}"


def _best(values: Sequence[float | None], higher_is_better: bool) -> float | None:
    present = [v for v in values if v is not None]
    if not present:
        return None
    return max(present) if higher_is_better else min(present)


def comparison_table(
    ours: Metrics,
    paper: Mapping[str, Mapping[str, Mapping[str, float | None]]],
    models: Sequence[str],
    metric: str,
    *,
    higher_is_better: bool,
) -> str:
    """One metric for ``models``: ``ours / paper`` per combination (paper keyed combo -> model)."""
    keys = combination_order(set(paper) | {k for arch in models for k in ours.get(arch, {})})
    head = "| vehicles | obstacles | " + " | ".join(DISPLAY.get(m, m) for m in models) + " |"
    lines = [head, "|---|---|" + "---|" * len(models)]
    for key in keys:
        mine = [ours.get(m, {}).get(key, {}).get(metric) for m in models]
        best = _best(mine, higher_is_better)
        cells = []
        for model, value in zip(models, mine):
            text = _fmt(value, metric)
            present = {v for v in mine if v is not None}
            if value is not None and value == best and len(present) > 1:  # no bold when all tie
                text = f"**{text}**"
            reference = paper.get(key, {}).get(model, {}).get(metric)
            cells.append(f"{text} / {_fmt(reference, metric)}")
        lines.append(f"| {_row_label(key)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table1(ours: Metrics) -> str:
    paper = paper_results()["table1"]
    models = ("agnn", "gain", "transformer", "edgeconv", "mlp")
    return (
        "### Success-to-goal rate (higher is better)\n\n"
        + comparison_table(ours, paper, models, "success_to_goal", higher_is_better=True)
        + "\n\n### Collision rate, collisions per metre travelled (lower is better)\n\n"
        + comparison_table(ours, paper, models, "collision_rate", higher_is_better=False)
    )


def ablation_table(ours: Metrics) -> str:
    paper = paper_results()["ablation"]
    variants = ("agnn", "agnn_no_concat", "agnn_no_unet", "transformer")
    return (
        "### Success-to-goal rate\n\n"
        + comparison_table(ours, paper, variants, "success_to_goal", higher_is_better=True)
        + "\n\n### Collision rate\n\n"
        + comparison_table(ours, paper, variants, "collision_rate", higher_is_better=False)
    )


def step_efficiency_table(ours: Metrics, arch: str = "agnn") -> str:
    """Step efficiency, the share of episodes in which every vehicle succeeds, trajectory efficiency."""
    paper = paper_results()["table1"]
    mine = ours.get(arch, {})
    lines = [
        "| vehicles | obstacles | step efficiency (ours / paper) | episodes used | all vehicles succeed | "
        "trajectory efficiency |",
        "|---|---|---|---|---|---|",
    ]
    for key in combination_order(set(paper) | set(mine)):
        m = mine.get(key, {})
        ref = paper.get(key, {}).get(arch, {}).get("step_efficiency")
        used = m.get("step_efficiency_episodes")
        lines.append(
            f"| {_row_label(key)} | {_fmt(m.get('step_efficiency'), 'x')} / {_fmt(ref, 'x')} | "
            f"{'–' if used is None else used} | {_fmt(m.get('all_success_share'), 'x')} | "
            f"{_fmt(m.get('trajectory_efficiency'), 'x')} |"
        )
    return "\n".join(lines)


def fidelity_table(original: Mapping[str, Mapping[str, float | None]]) -> str:
    """The released checkpoint in our evaluator, beside the authors' code and the paper."""
    ref = paper_results()["original_code_on_checkpoint"]["rows"]
    paper = paper_results()["table1"]
    lines = [
        "| vehicles | obstacles | success: ours | authors' code (300) | paper | Δ vs authors' code | "
        "collision rate: ours | authors' code | paper | all vehicles succeed | episodes |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key in combination_order(set(paper) | set(original)):
        m = original.get(key, {})
        r = ref.get(key, {})
        p = paper.get(key, {}).get("agnn", {})
        ours_s, ref_s = m.get("success_to_goal"), r.get("success_to_goal")
        delta = "–" if ours_s is None or ref_s is None else f"{ours_s - ref_s:+.3f}"
        rates = [_fmt(d.get("collision_rate"), "collision_rate") for d in (m, r, p)]
        lines.append(
            f"| {_row_label(key)} | {_fmt(ours_s, 'x')} | {_fmt(ref_s, 'x')} | "
            f"{_fmt(p.get('success_to_goal'), 'x')} | {delta} | {' | '.join(rates)} | "
            f"{_fmt(m.get('all_success_share'), 'x')} | {m.get('episodes', '–')} |"
        )
    return "\n".join(lines)


def runtime_table(runtime: Mapping[str, Mapping[str, float | None]], models: Sequence[str]) -> str:
    """Milliseconds per control step: the MPC expert and each model, ours beside the paper's."""
    paper = paper_results()["runtime_seconds_per_step"]
    head = "| vehicles | obstacles | MPC expert (ours / paper) | " + " | ".join(
        f"{DISPLAY.get(m, m)}" + (" (ours / paper CPU)" if m == "agnn" else "") for m in models
    )
    lines = [head + " |", "|---|---|---|" + "---|" * len(models)]

    def ms(value: float | None) -> str:
        return "–" if value is None else f"{value:.2f}"

    for key in combination_order(set(paper) | set(runtime)):
        mine, ref = runtime.get(key, {}), paper.get(key, {})
        mpc_ref = None if ref.get("mpc_s") is None else 1000 * ref["mpc_s"]
        cells = [f"{ms(mine.get('expert'))} / {ms(mpc_ref)}"]
        for model in models:
            cell = ms(mine.get(model))
            if model == "agnn":
                cpu = None if ref.get("agnn_cpu_s") is None else 1000 * ref["agnn_cpu_s"]
                cell += f" / {ms(cpu)}"
            cells.append(cell)
        lines.append(f"| {_row_label(key)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def runtime_page(runtime: Mapping[str, Mapping]) -> str:
    """``reports/timing/runtime.md``: the runtime stage's table (supplementary Table III), with how
    it was measured (its ``_meta``)."""
    from multinav.reporting.paper import REPORT_ORDER

    rows = {k: v for k, v in runtime.items() if k != "_meta"}
    models = [m for m in REPORT_ORDER if any(m in row for row in rows.values())]
    meta = runtime.get("_meta", {})
    return (
        "# Runtime per control step, milliseconds (supplementary Table III)\n\n"
        "Written by the stage `runtime` (`dvc repro runtime`), outside its DVC outputs: wall times differ "
        "from run to run, and every DVC output is the same bytes on every run of one machine.\n\n"
        f"Measured in one run on {meta.get('machine', 'this machine')}, batch 1, "
        f"{meta.get('torch_threads', '?')} torch thread(s), the controller alone, warm-up excluded; "
        f"the paper's numbers are from an Intel i7-10750H. MPC: our `{meta.get('expert_solver', '?')}` "
        "expert, the paper's SLSQP with finite differences.\n\n" + runtime_table(rows, models) + "\n"
    )


def _controller(name: str) -> str:
    """A controller's display name; ``{arch}_filtered`` is that controller behind the safety filter
    (``{arch}_filtered_{tag}``: with other filter settings, named by the tag), ``{variant}/{arch}``
    the controller of a committed variant."""
    variant, _, name = name.rpartition("/")
    base, filtered, tag = name.partition("_filtered")
    shown = DISPLAY.get(base, base) + (f" (`{variant}`)" if variant else "")
    if not filtered:
        return shown
    return shown + " + safety filter" + (f" ({tag.removeprefix('_').replace('_', ' ')})" if tag else "")


def scale_table(ours: Mapping[str, Mapping[str, Mapping[str, Mapping]]], anchors: Mapping[str, Mapping]) -> str:
    """Markdown: the scale grid, one line per arena and combination; per controller of ``ours``
    (``{controller: {arena: {key: summary}}}``) its success / all-success share / collisions per
    metre, then the published ``anchors`` (``{arena: {key: {name: success}}}``) as columns."""
    controllers = [c for c in ours if ours[c]]
    rows = []
    for arena in ("fixed", "growing"):
        keys = {k for c in controllers for k in ours[c].get(arena, {})} | set(anchors.get(arena, {}))
        rows += [(arena, key) for key in combination_order(keys)]
    names = list(dict.fromkeys(n for arena in anchors.values() if isinstance(arena, Mapping)
                               for entry in arena.values() for n in entry))  # fmt: skip
    head = ["arena", "vehicles", "obstacles", "start square, steps"]
    head += [f"{_controller(c)}: success / all / coll. per m" for c in controllers] + names
    lines = ["| " + " | ".join(head) + " |", "|---|---:|---:|---|" + "---:|" * (len(controllers) + len(names))]
    for arena, key in rows:
        v, o = combination_counts(key)
        found = [ours[c].get(arena, {}).get(key) for c in controllers]
        some = next((f for f in found if f), None)
        size = f"{2 * some['start_half_width']:.0f} m, {some['max_steps']}" if some else "–"
        cells = [
            "–" if f is None else f"{f['success_to_goal']:.3f} / {f['all_success_share']:.3f} / "
            f"{_fmt(f['collision_rate'], 'collision_rate')}"
            for f in found
        ]
        published = anchors.get(arena, {}).get(key, {})
        cells += ["–" if n not in published else f"{published[n]:g}" for n in names]
        lines.append(f"| {arena} | {v} | {o} | {size} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paper_rows() -> Metrics:
    """The paper's rows per model (``{model: {combination: metrics}}``): Table I's five models and
    the ablations of supplementary Table II."""
    rows: dict[str, dict] = {}
    for table in ("table1", "ablation"):
        for key, models in paper_results()[table].items():
            for model, values in models.items():
                rows.setdefault(model, {}).setdefault(key, values)
    return rows


def runs_table(runs: Mapping[str, Metrics], models: Sequence[str]) -> str:
    """Markdown: one line per model, one column per run of ``runs`` (``{name: metrics}``) and one
    for the paper; each cell the run's means over its rows
    (:func:`~multinav.evaluation.metrics.headline`): success-to-goal over every row / over the
    rows with 3 or more vehicles / collisions per metre."""
    columns = {**runs, "paper": paper_rows()}

    def cell(rows) -> str:
        if not rows:
            return "–"
        means = headline(rows)
        return " / ".join((_fmt(means["success"], "success_to_goal"), _fmt(means["success_3plus"], "success_to_goal"),
                           _fmt(means["collisions_per_m"], "collision_rate")))  # fmt: skip

    lines = ["| model | " + " | ".join(columns) + " |", "|---|" + "---|" * len(columns)]
    for model in models:
        lines.append(f"| {DISPLAY.get(model, model)} | "
                     + " | ".join(cell(run.get(model)) for run in columns.values()) + " |")  # fmt: skip
    return "\n".join(lines)
