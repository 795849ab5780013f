"""Every module a stage's script can run is among the stage's dvc.yaml dependencies, so a change
to it reruns the stage: the import closure of ``pipeline/{stage}.py`` (imports at module level and
inside functions, ``if TYPE_CHECKING:`` blocks aside), checked against the declared paths."""

import ast
import re
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "src" / "multinav"

NOT_DEPENDENCIES = {
    "src/multinav/__init__.py": "the version string",
    "src/multinav/files.py": "atomic writes: where bytes land, not what they are",
    "src/multinav/training/tracking.py": "MLflow logging, outside every output",
    "src/multinav/config.py": "the params schema: values reach a stage only as the params it declares, and "
    "`validate` refuses a key left to a default; the stages that run its arena rules declare it",
}
"""Modules that may run in a stage without being its dependency, and why. Package ``__init__``
files that hold only a docstring need no entry."""


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _type_checking_only(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports(path: Path) -> set[str]:
    """The package modules ``path`` imports anywhere, parents of dotted names included."""
    found, todo = set(), [ast.parse(path.read_text())]
    while todo:
        node = todo.pop()
        if _type_checking_only(node):
            continue
        todo.extend(ast.iter_child_nodes(node))
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            found |= {".".join(parts[:i]) for i in range(1, len(parts) + 1)} & set(MODULES)
    return found


def closure(script: Path) -> set[Path]:
    seen, todo = set(), list(imports(script))
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.add(name)
            todo.extend(imports(MODULES[name]))
    return {MODULES[name] for name in seen}


def _docstring_only(path: Path) -> bool:
    body = ast.parse(path.read_text()).body
    return all(isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant) for s in body)


def _stages() -> dict[str, dict]:
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    return {name: stage.get("do", stage) for name, stage in stages.items()}


def undeclared(script: Path, deps: list[str]) -> list[str]:
    def covered(rel: str) -> bool:
        return any(rel == d or rel.startswith(d.rstrip("/") + "/") for d in deps)

    found = {str(p.relative_to(REPO)) for p in closure(script) if not _docstring_only(p)}
    return sorted(rel for rel in found if not covered(rel) and rel not in NOT_DEPENDENCIES)


def test_the_closure_follows_imports_inside_functions_and_skips_type_checking_blocks():
    train = {str(p.relative_to(PACKAGE)) for p in closure(REPO / "pipeline" / "train.py")}
    assert "models/u_attention.py" in train  # imported inside registry.build_model only
    assert "expert/rollout.py" not in train  # data/labels.py names it for type checking only
    assert "training/mining.py" not in train  # train reads mined samples through training/mined.py


def test_a_missing_dependency_is_named(tmp_path):
    script = tmp_path / "stage.py"
    script.write_text("def main():\n    from multinav.training.mined import mined_samples\n")
    missing = undeclared(script, [])
    assert "src/multinav/training/mined.py" in missing and "src/multinav/training/labels.py" in missing
    assert "src/multinav/files.py" not in missing


@pytest.mark.parametrize("name", [n for n in _stages() if n != "validate"])
def test_every_module_a_stage_runs_is_a_dependency_of_it(name):
    stage = _stages()[name]
    script = re.search(r"python (pipeline/\S+\.py)", stage["cmd"]).group(1)
    deps = [d for d in stage["deps"] if "${" not in d]
    assert script in deps
    assert undeclared(REPO / script, deps) == []


def test_validate_depends_on_what_it_runs():
    deps = _stages()["validate"]["deps"]
    assert {"src/multinav/config.py", "src/multinav/cli.py", "src/multinav/__main__.py"} <= set(deps)
