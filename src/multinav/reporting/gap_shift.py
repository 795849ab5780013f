"""Where a student of the released checkpoint errs: on the teacher's states or on its own, on the
scenes it trained on or on new ones.

A student is a study point whose targets are the released checkpoint's controls: trained on its
own rollouts (``expert.solver: policy`` with ``expert.policy: original``) or on the expert's
states relabelled by it (``train.teacher: original``), so its targets are one known function. Student and
teacher are rolled out in closed loop, without noise, from the same scenes. At every state visited
before an episode ends, the error is the squared distance between the two controls, summed over
pedal and steering and averaged over the vehicles:

- on the **teacher's states** it is the imitation error the training minimised, measured along the
  teacher's own paths;
- on the **student's own states** it is the error the student meets when it drives: the states its
  own mistakes lead to, which no sample showed it (behaviour cloning's compounding error).

Scenes are the first K of each combination the student trained on, drawn twice: from its own
training split (**seen**: their noisy rollouts were its samples; redrawn from its params, the
sampler is seeded per scene) and from the committed test set (**unseen**). The first ``EARLY``
steps, where a vehicle sets off from rest and commits to a way round the obstacles, are reported
apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from multinav.world.batch import SceneBatch

EARLY = 20
"""Steps counted as the start of an episode."""


@dataclass(frozen=True)
class ShiftErrors:
    """A student's mean control error on the teacher's states and on its own, over all visited
    steps and over the first ``EARLY``; ``scenes`` rolled out."""

    teacher_states: float
    teacher_states_early: float
    own_states: float
    own_states_early: float
    scenes: int


def _errors_along(run, judge, student) -> tuple[np.ndarray, np.ndarray]:
    """(per visited step, the vehicles' mean squared control difference; its step index) of
    ``run``'s episodes, the two policies asked on the same states."""
    b, t = np.nonzero(np.arange(run.states.shape[1] - 1)[None] < run.steps[:, None])
    s = run.scenes
    mask = s.vehicle_mask[b]
    errors = []
    for a in range(0, len(b), 4096):
        i, j = b[a : a + 4096], t[a : a + 4096]
        batch = SceneBatch(run.states[i, j], s.targets[i], s.vehicle_mask[i], s.obstacles[i], s.obstacle_mask[i])
        errors.append(((judge(batch) - student(batch)) ** 2).sum(-1))
    per_vehicle = np.concatenate(errors)
    return np.where(mask, per_vehicle, 0.0).sum(1) / mask.sum(1), t


def shift_errors(student, teacher, batch: SceneBatch, model, max_steps: int, stop) -> ShiftErrors:
    """:class:`ShiftErrors` of ``student`` against ``teacher`` (policies) on the scenes of ``batch``."""
    from multinav.evaluation.closed_loop import rollout

    on_teacher, t_teacher = _errors_along(rollout(teacher, batch, model, max_steps, stop), teacher, student)
    on_own, t_own = _errors_along(rollout(student, batch, model, max_steps, stop), teacher, student)
    return ShiftErrors(
        teacher_states=float(on_teacher.mean()), teacher_states_early=float(on_teacher[t_teacher < EARLY].mean()),
        own_states=float(on_own.mean()), own_states_early=float(on_own[t_own < EARLY].mean()), scenes=batch.size,
    )  # fmt: skip


def student_shift(variant: Path, test_rows: list, per_combination: int) -> dict[str, ShiftErrors] | None:
    """``{"seen": ..., "unseen": ...}`` for the A-GNN shipped in the folder ``variant``, on the first
    ``per_combination`` scenes of every combination it trained on (and the test set holds); None
    unless it is a student of the released checkpoint with its weights kept."""
    import yaml

    from multinav.data.scenario_sets import draw_split
    from multinav.evaluation.controllers import load_controller
    from multinav.params import load_params
    from multinav.world.dynamics import BicycleModel
    from multinav.world.stopping import StopRule

    weights = variant / "models" / "agnn.pt"
    raw = yaml.safe_load((variant / "params.yaml").read_text()) or {}
    expert, train = raw.get("expert", {}), raw.get("train", {})
    rollouts = (expert.get("solver"), expert.get("policy")) == ("policy", "original")
    if not weights.is_file() or not (rollouts or train.get("teacher") == "original"):
        return None
    params = load_params(variant / "params.yaml")
    tested: dict[str, list] = {}
    for _, _, scenario in test_rows:
        tested.setdefault(scenario.key, []).append(scenario)
    combos = [c.model_copy(update={"scenarios": min(per_combination, c.scenarios, len(tested[c.key]))})
              for c in params.sample.train if c.key in tested]  # never a scene it did not train on
    seen = [s for _, _, s in draw_split("train", combos, params.sample.seed, params.sample.layout,
                                        params.sample.collision_mode)]  # fmt: skip
    unseen = [s for c in combos for s in tested[c.key][:per_combination]]
    teacher, _ = load_controller("original", None, params.world)
    student, _ = load_controller("agnn", weights, params.world)
    model, stop = BicycleModel.from_params(params.world), StopRule.from_params(params.evaluate)
    return {name: shift_errors(student, teacher, SceneBatch.from_scenarios(scenes), model,
                               params.evaluate.max_steps, stop)
            for name, scenes in (("seen", seen), ("unseen", unseen))}  # fmt: skip


def shift_table(rows: dict[str, dict[str, ShiftErrors]]) -> str:
    """Markdown: a line per student, its errors on seen and unseen scenes."""
    lines = ["| student | scenes per split | teacher's states, seen | first 20 steps | teacher's states, unseen | "
             "first 20 steps | own states, seen | own states, unseen | first 20 steps |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for name, r in rows.items():
        seen, unseen = r["seen"], r["unseen"]
        lines.append(f"| `{name}` | {seen.scenes} | {seen.teacher_states:.3f} | {seen.teacher_states_early:.3f} | "
                     f"{unseen.teacher_states:.3f} | {unseen.teacher_states_early:.3f} | {seen.own_states:.3f} | "
                     f"{unseen.own_states:.3f} | {unseen.own_states_early:.3f} |")  # fmt: skip
    return "\n".join(lines)


def shift_findings(rows: dict[str, dict[str, ShiftErrors]]) -> list[str]:
    """The two ratios the table allows, each from its smallest to its largest student: new scenes
    against seen ones at the start of an episode, and the student's own states against the
    teacher's on new scenes."""
    if not rows:
        return []

    def spread(ratio) -> str:
        values = {name: ratio(r) for name, r in rows.items()}
        lo, hi = min(values, key=values.get), max(values, key=values.get)
        return f"{values[lo]:.1f}× (`{lo}`) to {values[hi]:.1f}× (`{hi}`)"

    start = spread(lambda r: r["unseen"].teacher_states_early / r["seen"].teacher_states_early)
    own = spread(lambda r: r["unseen"].own_states / r["unseen"].teacher_states)
    return [
        f"On the teacher's own paths, in the first {EARLY} steps of an episode, a student errs from {start} "
        "as much on new scenes as on scenes it trained on: above 1, what it learnt of setting off is tied "
        "to the scenes it saw.",
        f"On new scenes, its error on the states it drives into is from {own} its error on the teacher's: "
        "its own mistakes take it where its samples were not (compounding error).",
    ]


def shift_section(variants_dir: Path, test_scenarios: Path | None, per_combination: int) -> list[str]:
    """The section of the study: the table and its findings over every student of the released
    checkpoint among the variants; nothing without the test set or with ``per_combination`` 0."""
    from multinav.data.scenario_sets import read_scenarios

    if test_scenarios is None or per_combination == 0:
        return []
    rows = read_scenarios(test_scenarios)
    shifts = {d.name: r for d in sorted(Path(variants_dir).iterdir())
              if d.is_dir() and (r := student_shift(d, rows, per_combination)) is not None}  # fmt: skip
    if not shifts:
        return []
    return ["## Where the students of the released checkpoint err",
            "Each point trained on the released checkpoint's controls (its own rollouts, or the expert's "
            "states relabelled by it), rolled out beside it from the same "
            "scenes without noise (`reporting/gap_shift.py`): the mean squared difference of the two controls "
            "at every visited step, on the teacher's states and on the student's own, on scenes of its "
            f"training set (seen) and of the test set (unseen), the first {per_combination} of each "
            f"combination it trained on; \"first {EARLY} steps\" is the start of each episode.",
            shift_table(shifts), *[f"- {line}" for line in shift_findings(shifts)]]  # fmt: skip
