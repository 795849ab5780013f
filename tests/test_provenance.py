"""Code fingerprints (:mod:`multinav.provenance`): blind to docstrings and comments, sensitive to
code, and covering exactly the modules a labelling or a training runs."""

import subprocess
import sys
import textwrap

import pytest
from default_params import default_params_raw

from multinav.config import ModelParams, parse_params
from multinav.expert.labeling import label_modules
from multinav.expert.solvers import solver_from_params
from multinav.models.registry import TRAINABLE, build_model, member_modules
from multinav.provenance import NOT_COMPUTATION, code_fingerprint, import_closure, syntax_digest
from multinav.training.run import TRAINING_MODULES

SOURCE = '''
"""A module."""

RATE = 0.5  # a comment


class Step:
    """A step."""

    size: float = 1.0
    """An attribute's docstring."""

    def apply(self, x):
        """Move x."""
        return x + RATE * self.size
'''


@pytest.mark.parametrize("edit, same", [
    (lambda s: s.replace('"""Move x."""', '"""Move x by half a step."""'), True),
    (lambda s: s.replace("# a comment", "# another comment"), True),
    (lambda s: s.replace('    """An attribute\'s docstring."""\n', ""), True),
    (lambda s: s.replace("x + RATE", "x  +  RATE"), True),
    (lambda s: s.replace("RATE = 0.5", "RATE = 0.25"), False),
    (lambda s: s.replace("x + RATE", "x - RATE"), False),
    (lambda s: s.replace('"""Move x."""\n        return', 'return'), True),
])  # fmt: skip
def test_the_digest_ignores_docstrings_comments_and_layout_but_not_code(tmp_path, edit, same):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text(textwrap.dedent(SOURCE))
    b.write_text(edit(textwrap.dedent(SOURCE)))
    assert a.read_text() != b.read_text()
    assert (syntax_digest(a) == syntax_digest(b)) is same


def _solver_modules(solver) -> set[str]:
    found = {type(solver).__module__}
    for inner in [getattr(solver, "vehicle", None), *getattr(solver, "members", [])]:
        if inner is not None:
            found |= _solver_modules(inner)
    return found


@pytest.mark.parametrize("expert, absent", [
    ({"solver": "slsqp_fd"}, {"multinav.expert.ipopt", "multinav.expert.local"}),
    ({"solver": "ipopt"}, {"multinav.expert.local"}),
    ({"solver": "best"}, {"multinav.expert.local"}),
    ({"solver": "slsqp", "scope": "local"}, {"multinav.expert.ipopt"}),
])  # fmt: skip
def test_the_label_fingerprint_covers_the_solver_that_runs_and_no_other(tmp_path, expert, absent):
    raw = default_params_raw(tmp_path)
    params = parse_params({**raw, "expert": {**raw["expert"], **expert}})
    closure = import_closure(label_modules(params.expert))
    assert _solver_modules(solver_from_params(params.expert, params.world)) <= closure
    assert {"multinav.expert.cost", "multinav.expert.rollout", "multinav.world.dynamics"} <= closure
    assert not closure & absent


@pytest.mark.parametrize("arch", TRAINABLE)
def test_the_training_fingerprint_covers_every_layer_of_the_architecture(arch):
    closure = import_closure((*TRAINING_MODULES, *member_modules(arch)))
    model = build_model(arch, ModelParams(hidden=8, blocks=1))
    layers = {type(m).__module__ for m in model.modules() if type(m).__module__.startswith("multinav")}
    assert layers and layers <= closure
    assert "multinav.models.gain" in closure or arch != "gain"
    if arch == "mlp":  # another architecture's layer is not the MLP's code
        assert "multinav.models.gain" not in closure
    assert not closure & {"multinav.expert.solvers", "multinav.evaluation.runner", "multinav.training.mining"}


def test_the_fingerprint_is_the_same_in_a_fresh_process_and_leaves_out_non_computation():
    entries = (*TRAINING_MODULES, *member_modules("agnn"))
    code = f"from multinav.provenance import code_fingerprint; print(code_fingerprint({entries!r}))"
    fresh = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert fresh == code_fingerprint(entries)
    assert "multinav.config" in import_closure(entries) and "multinav.config" in NOT_COMPUTATION
