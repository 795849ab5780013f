"""Every module a stage's script can run is among the stage's dvc.yaml dependencies, so a change
to it reruns the stage: the import closure of ``pipeline/{stage}.py``
(:func:`multinav.provenance.import_closure`, every registry member included), checked against the
declared paths."""

import re
import sys
from pathlib import Path

import pytest
import yaml

from multinav.provenance import NOT_COMPUTATION, import_closure, module_path

REPO = Path(__file__).resolve().parents[1]


def _docstring_only(path: Path) -> bool:
    import ast

    return all(isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant) for s in ast.parse(path.read_text()).body)


def _stages() -> dict[str, dict]:
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    return {name: stage.get("do", stage) for name, stage in stages.items()}


def undeclared(script: Path, deps: list[str]) -> list[str]:
    """The files the script can run that no dependency in ``deps`` covers."""
    def covered(rel: str) -> bool:
        return any(rel == d or rel.startswith(d.rstrip("/") + "/") for d in deps)

    modules = import_closure([script], follow_registries=True) - set(NOT_COMPUTATION)
    files = {str(module_path(m).relative_to(REPO)) for m in modules if not _docstring_only(module_path(m))}
    return sorted(rel for rel in files if not covered(rel))


def test_the_closure_follows_imports_inside_functions_and_skips_type_checking_blocks():
    train = import_closure([REPO / "pipeline" / "train.py"], follow_registries=True)
    assert "multinav.models.u_attention" in train  # imported inside registry's factories only
    assert "multinav.expert.rollout" not in train  # labels hold the expert's record (data/trajectories.py)
    assert "multinav.mining" not in train  # train reads mined samples through training/mined.py


def test_a_missing_dependency_is_named(tmp_path):
    script = tmp_path / "stage.py"
    script.write_text("def main():\n    from multinav.training.mined import mined_samples\n")
    missing = undeclared(script, ["src/multinav/training/imitation_set.py"])
    assert "src/multinav/training/mined.py" in missing and "src/multinav/training/imitation_set.py" not in missing
    assert "src/multinav/files.py" not in missing  # not computation


@pytest.mark.parametrize("name", [n for n in _stages() if n != "validate"])
def test_every_module_a_stage_runs_is_a_dependency_of_it(name):
    stage = _stages()[name]
    script = re.search(r"python (pipeline/\S+\.py)", stage["cmd"]).group(1)
    deps = [d for d in stage["deps"] if "${" not in d]
    assert script in deps
    assert undeclared(REPO / script, deps) == []


def test_validate_depends_on_what_it_runs():
    deps = _stages()["validate"]["deps"]
    assert {"src/multinav/params", "src/multinav/cli.py", "src/multinav/__main__.py"} <= set(deps)


def test_every_stage_runs_the_package_of_its_own_checkout(tmp_path):
    """A queued experiment runs in a copy of the repository (``.dvc/tmp/exps``); the editable
    install points at the main workspace, so without ``PYTHONPATH=src`` the copy's stages would
    import the workspace's code, whatever its state, instead of the experiment's own commit."""
    import os
    import subprocess

    prefixes = {name: stage["cmd"].split("python", 1)[0] for name, stage in _stages().items()}
    assert set(prefixes.values()) == {"PYTHONPATH=src "}, prefixes
    copy = tmp_path / "src" / "multinav"
    copy.mkdir(parents=True)
    (copy / "__init__.py").write_text("")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    shown = subprocess.run(f"{prefixes['validate']}{sys.executable} -c 'import multinav; print(multinav.__file__)'",
                           shell=True, cwd=tmp_path, env=env, capture_output=True, text=True, check=True)  # fmt: skip
    assert Path(shown.stdout.strip()).resolve() == (copy / "__init__.py").resolve()
