"""Where a student errs (reporting/gap_shift.py): closed-form students against a known teacher, the
findings' ratios, and a committed student of the released checkpoint."""

import shutil

import numpy as np
import pytest
from default_params import REPO

from multinav.data.scenario_sets import draw_split
from multinav.evaluation.policies import GoalSeekingPolicy
from multinav.params import load_params
from multinav.reporting.gap_shift import ShiftErrors, shift_errors, shift_findings, student_shift
from multinav.world.batch import SceneBatch
from multinav.world.dynamics import BicycleModel
from multinav.world.stopping import StopRule

MODEL = BicycleModel.default()
STUDENT = REPO / "reports" / "variants" / "teacher_v1_scenes3x_paper_schedule"


def _scenes() -> SceneBatch:
    params = load_params(REPO / "params.yaml")
    combos = [c.model_copy(update={"scenarios": 3}) for c in params.sample.train if c.key in ("v1_o2", "v2_o1")]
    return SceneBatch.from_scenarios([s for _, _, s in draw_split("test", combos, 0, params.sample.layout)])


class Offset:
    """The teacher's controls plus ``delta`` on every real vehicle's pedal, NaN on padded slots."""

    def __init__(self, teacher, delta: float):
        self.teacher, self.delta = teacher, delta

    def __call__(self, batch: SceneBatch) -> np.ndarray:
        u = self.teacher(batch).copy()
        u[..., 0] += self.delta
        u[~batch.vehicle_mask] = np.nan
        return u


def test_a_student_equal_to_its_teacher_errs_nowhere():
    teacher = GoalSeekingPolicy(model=MODEL)
    e = shift_errors(teacher, teacher, _scenes(), MODEL, 60, StopRule.default())
    assert (e.teacher_states, e.teacher_states_early, e.own_states, e.own_states_early) == (0, 0, 0, 0)
    assert e.scenes == 6


def test_a_constant_offset_costs_its_square_on_every_state_and_padding_is_ignored():
    teacher = GoalSeekingPolicy(model=MODEL)
    e = shift_errors(Offset(teacher, 0.3), teacher, _scenes(), MODEL, 60, StopRule.default())
    for value in (e.teacher_states, e.teacher_states_early, e.own_states, e.own_states_early):
        assert value == pytest.approx(0.09, abs=1e-12)


def test_the_findings_are_the_ratios_of_the_table():
    rows = {"a": {"seen": ShiftErrors(0.05, 0.1, 0.1, 0.2, 10), "unseen": ShiftErrors(0.2, 0.3, 0.5, 0.6, 10)},
            "b": {"seen": ShiftErrors(0.05, 0.1, 0.1, 0.2, 10), "unseen": ShiftErrors(0.1, 0.4, 0.15, 0.6, 10)}}
    start, own = shift_findings(rows)
    assert "from 3.0× (`a`) to 4.0× (`b`) as much on new scenes" in start  # 0.3 / 0.1, 0.4 / 0.1
    assert "from 1.5× (`b`) to 2.5× (`a`) its error on the teacher's" in own  # 0.15 / 0.1, 0.5 / 0.2
    assert shift_findings({}) == []


def test_only_a_student_of_the_released_checkpoint_with_its_weights_is_read(tmp_path):
    params = load_params(STUDENT / "params.yaml")
    tested = [c.model_copy(update={"scenarios": 2}) for c in params.sample.train]
    rows = list(draw_split("test", tested, params.sample.seed, params.sample.layout))
    shift = student_shift(STUDENT, rows, per_combination=2)
    assert shift["seen"].scenes == shift["unseen"].scenes == 2 * len(tested)
    assert all(0 < v < 4 for s in shift.values() for v in (s.teacher_states, s.own_states))

    copy = tmp_path / "expert_labels"
    shutil.copytree(STUDENT, copy)
    (copy / "params.yaml").write_text((copy / "params.yaml").read_text().replace("solver: policy", "solver: slsqp_fd"))
    assert student_shift(copy, rows, per_combination=2) is None  # its labels are the MPC's
    (copy / "models" / "agnn.pt").unlink()
    shutil.copy(STUDENT / "params.yaml", copy / "params.yaml")
    assert student_shift(copy, rows, per_combination=2) is None  # no weights to roll out
