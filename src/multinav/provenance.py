"""Which code computed a kept result: the fingerprint that resumable stages store beside their work.

DVC reruns a stage when a dependency's bytes change. The stages that resume (``label``'s shards,
``train``'s checkpoints, ``mine``'s rounds) then keep every piece of work whose inputs are the
same, and the code is one of those inputs: :func:`code_fingerprint` hashes the syntax trees of the
package modules a computation runs, docstrings dropped. An edit of a comment or a docstring keeps
the work; any other edit of those modules redoes it.

The digest is of a canonical form of the syntax tree (node types and their non-empty fields), not
of :func:`ast.dump`, whose text changes between Python versions. The modules are the static import
closure of named entry modules (imports at module level and in functions, ``if TYPE_CHECKING:``
blocks aside), with two limits:

- a *registry* (:data:`REGISTRIES`) imports its members inside the functions that choose one; the
  closure does not follow those imports, and the caller names its choice among the entries (the
  local expert's labels do not depend on IPOPT's module, nor the MLP's weights on GAIN's layer);
- :data:`NOT_COMPUTATION` lists the modules that run without deciding a number.
"""

from __future__ import annotations

import ast
import hashlib
from collections.abc import Iterable
from functools import cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent

NOT_COMPUTATION = {
    "multinav": "the version string",
    "multinav.files": "atomic writes: where bytes land, not what they are",
    "multinav.tracking": "MLflow logging, outside every output",
    "multinav.provenance": "this module: it names the code, it computes nothing",
    "multinav.threads": "the thread count: the machine's share, like the library versions",
}
"""Modules that a computation imports but whose code decides none of its numbers, and why."""

REGISTRIES = ("multinav.expert.solvers", "multinav.models.registry")
"""Modules that import the member they are asked for inside a function."""


def module_path(name: str) -> Path:
    """The source file of package module ``name``."""
    relative = Path(*name.split(".")[1:])
    package = PACKAGE / relative / "__init__.py"
    return package if package.is_file() else (PACKAGE / relative).with_suffix(".py")


def module_names() -> set[str]:
    """Every module of the package."""
    names = set()
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        names.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def _type_checking_only(node: ast.AST) -> bool:
    """``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``): its body never runs."""
    return isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")


def imports(path: Path, known: set[str], in_functions: bool = True) -> set[str]:
    """The modules of ``known`` that the source file ``path`` imports (parent packages included),
    those imported inside functions only if ``in_functions``."""
    found, todo = set(), [ast.parse(path.read_bytes())]
    while todo:
        node = todo.pop()
        if not in_functions and isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        if _type_checking_only(node):
            todo.extend(node.orelse)
            continue
        todo.extend(ast.iter_child_nodes(node))
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            raise ValueError(f"{path}:{node.lineno}: a relative import; the package imports by absolute name")
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            found |= {".".join(parts[:i]) for i in range(1, len(parts) + 1)} & known
    return found


def import_closure(entries: Iterable[str | Path], follow_registries: bool = False) -> set[str]:
    """The package modules that running ``entries`` (module names, or source files such as a
    pipeline script) can import; a registry's member imports only with ``follow_registries``."""
    known = module_names()
    seen: set[str] = set()
    todo: list[str] = []
    for entry in entries:
        if isinstance(entry, Path):
            todo.extend(imports(entry, known))
        else:
            todo.append(entry)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        todo.extend(imports(module_path(name), known, in_functions=follow_registries or name not in REGISTRIES))
    return seen


def _is_text(statement: ast.stmt) -> bool:
    """A bare string: a docstring, or an attribute's docstring; it computes nothing."""
    return isinstance(statement, ast.Expr) and isinstance(statement.value, ast.Constant) and isinstance(
        statement.value.value, str)  # fmt: skip


def _canonical(node: object) -> str:
    """The node's type and its non-empty fields, recursively: what the code says, in a form that
    does not change with the Python version that parsed it."""
    if isinstance(node, ast.AST):
        fields = (f"{name}={_canonical(value)}" for name in node._fields
                  if (value := getattr(node, name, None)) is not None and value != [])  # fmt: skip
        return f"({type(node).__name__} {' '.join(fields)})"
    if isinstance(node, list):
        return f"[{', '.join(map(_canonical, node))}]"
    return repr(node)


def syntax_digest(path: Path) -> str:
    """sha256 of the syntax tree of the source file ``path`` without its bare strings (docstrings),
    comments and layout: equal for two files that differ only there."""
    return _syntax_digest(Path(path).read_bytes())


@cache
def _syntax_digest(source: bytes) -> str:
    tree = ast.parse(source)
    for node in ast.walk(tree):
        for field in ("body", "orelse", "finalbody"):
            block = getattr(node, field, None)
            if isinstance(block, list) and any(_is_text(s) for s in block):
                setattr(node, field, [s for s in block if not _is_text(s)] or [ast.Pass()])
    return hashlib.sha256(_canonical(tree).encode()).hexdigest()


def code_fingerprint(entries: Iterable[str]) -> str:
    """sha256 over the docstring-free syntax trees of the modules that computing ``entries`` runs
    (:func:`import_closure`, minus :data:`NOT_COMPUTATION`), by module name."""
    digest = hashlib.sha256()
    for name in sorted(import_closure(entries) - set(NOT_COMPUTATION)):
        digest.update(f"{name}\n{syntax_digest(module_path(name))}\n".encode())
    return digest.hexdigest()
