"""Code fingerprints (:mod:`multinav.provenance`): blind to docstrings and comments, sensitive to
code, and covering exactly the modules a labelling or a training runs."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from multinav.expert.labeling import label_modules
from multinav.models.registry import TRAINABLE, member_modules
from multinav.params import EDGE_GEOMETRY_ARCHITECTURES, ExpertParams
from multinav.provenance import NOT_COMPUTATION, code_fingerprint, import_closure, module_names, syntax_digest
from multinav.training.run import TRAINING_MODULES

TESTS = Path(__file__).resolve().parent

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


def _loaded_after(code: str) -> set[str]:
    """The package modules (with a source file) a fresh interpreter holds after running ``code``."""
    script = code + "\nimport sys\nprint(' '.join(m for m in sys.modules if m.startswith('multinav')))"
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, cwd=TESTS)
    return set(run.stdout.split()) & module_names() - set(NOT_COMPUTATION)


@pytest.mark.parametrize("expert, absent", [
    ({"solver": "slsqp_fd"}, {"multinav.expert.ipopt", "multinav.expert.local"}),
    ({"solver": "ipopt"}, {"multinav.expert.local"}),
    ({"solver": "best"}, {"multinav.expert.local"}),
    ({"solver": "slsqp", "scope": "local", "local": {"group": 2}}, {"multinav.expert.ipopt"}),
])  # fmt: skip
def test_the_label_fingerprint_covers_every_module_a_solve_loads_and_no_other_solver(expert, absent):
    """Brute force: a fresh process imports the entry modules, builds the configured solver and
    solves a two-vehicle problem; every package module it then holds is in the closure."""
    entries = label_modules(ExpertParams(**expert))
    loaded = _loaded_after(
        f"import importlib\nfor m in {entries!r}: importlib.import_module(m)\n"
        "import numpy as np\nfrom expert_problems import random_problem\n"
        "from multinav.params import ExpertParams, WorldParams\nfrom multinav.expert.problem import Problem\n"
        "from multinav.expert.solvers import solver_from_params\n"
        f"solver = solver_from_params(ExpertParams(horizon=4, **{expert!r}), WorldParams())\n"
        "state, targets, obstacles, warm = random_problem(np.random.default_rng(0), 2, 1, 4)\n"
        "solver.solve(Problem(state, targets, obstacles), warm)")  # fmt: skip
    closure = import_closure(entries)
    assert "multinav.expert.solvers" in loaded and loaded <= closure, loaded - closure
    assert not closure & absent


def _sharing_members() -> list[tuple[str, ...]]:
    """The trainable architectures grouped by their member modules (one fingerprint closure each)."""
    groups: dict[tuple[str, ...], list[str]] = {}
    for arch in TRAINABLE:
        groups.setdefault(member_modules(arch), []).append(arch)
    return [tuple(archs) for archs in groups.values()]


@pytest.mark.parametrize("archs", _sharing_members(), ids="+".join)
def test_the_training_fingerprint_covers_every_module_a_training_loads(tmp_path, archs):
    """Brute force, as above: one epoch of each architecture that shares these member modules
    (edge geometry where it applies) in one fresh process."""
    entries = (*TRAINING_MODULES, *member_modules(archs[0]))
    lines = [f"import importlib\nfor m in {entries!r}: importlib.import_module(m)",
             "from synthetic_labels import synthetic_set\nfrom multinav.params import ModelParams, TrainParams",
             "from multinav.models.registry import build_model\nfrom multinav.training.loop import train_model",
             "train, val = synthetic_set(n_trajectories=6, steps=4).split(0.34, seed=0)"]  # fmt: skip
    for arch in archs:
        lines += [f"p = ModelParams(hidden=8, blocks=1, edge_geometry={arch in EDGE_GEOMETRY_ARCHITECTURES})",
                  f"train_model(build_model({arch!r}, p), train, val, TrainParams(max_epochs=1, batch_size=64), "
                  f"{str(tmp_path / arch)!r}, arch={arch!r}, model_params=p, data_hash='x', log=lambda _: None)"]
    loaded = _loaded_after("\n".join(lines))
    closure = import_closure(entries)
    assert member_modules(archs[0])[0] in loaded and loaded <= closure, loaded - closure
    others = {module for name in TRAINABLE for module in member_modules(name)} - set(member_modules(archs[0]))
    assert not closure & others - {"multinav.models.u_attention"}  # the backbone's attention is everyone's
    assert {arch for group in _sharing_members() for arch in group} == set(TRAINABLE)


def test_the_fingerprint_is_the_same_in_a_fresh_process_and_leaves_out_non_computation():
    entries = (*TRAINING_MODULES, *member_modules("agnn"))
    code = f"from multinav.provenance import code_fingerprint; print(code_fingerprint({entries!r}))"
    fresh = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert fresh == code_fingerprint(entries)
    closure = import_closure(entries)
    assert "multinav.files" in closure and "multinav.files" in NOT_COMPUTATION
    assert "multinav.params.root" in closure and "multinav.params.root" not in NOT_COMPUTATION  # model_for decides
