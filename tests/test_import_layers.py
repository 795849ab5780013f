"""The package's import graph (every import, at module level or inside a function) has no circles,
``world/`` imports nothing from the layers above it but the params schema, and the schema
nothing but the domain rules it checks (combination keys, arena rules: leaves of ``world/``)."""

import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "multinav"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            found |= {t for t in targets if t in modules}
        found.discard(name)
        # a package's __init__ re-exporting its modules is not an edge back into them
        graph[name] = {t for t in found if not (path.name == "__init__.py" and t.startswith(name + "."))}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_planted_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles():
    assert cycles(import_graph()) == []


@pytest.mark.parametrize("layer, allowed", [
    ("multinav.world", ("multinav.world", "multinav.params")),
    # threads: a leaf, for the stage entry; the domain rules the schema checks: leaves of world/
    ("multinav.params", ("multinav.params", "multinav.threads", "multinav.world.combinations", "multinav.world.arena")),
    ("multinav.tracking", ("multinav.tracking", "multinav.params", "multinav.files")),  # below what it logs
    ("multinav.training", ("multinav.training", "multinav.models", "multinav.data", "multinav.world",
                           "multinav.expert.statuses", "multinav.params", "multinav.tracking", "multinav.files",
                           "multinav.provenance", "multinav.threads")),  # not mining, evaluation or reporting
    ("multinav.evaluation", ("multinav.evaluation", "multinav.models", "multinav.data", "multinav.world",
                             "multinav.expert", "multinav.params", "multinav.tracking", "multinav.files",
                             "multinav.threads")),  # the expert: the runtime stage times it
    ("multinav.data", ("multinav.data", "multinav.world", "multinav.params", "multinav.files", "multinav.provenance",
                       "multinav.expert.statuses")),  # below the expert that writes its records
    ("multinav.world.combinations", ()),
    ("multinav.world.arena", ()),
])
def test_lower_layers_import_nothing_above_them(layer, allowed):
    graph = import_graph()
    wrong = {m: sorted(t for t in targets - {"multinav"} if not (allowed and t.startswith(allowed)))
             for m, targets in graph.items() if m.startswith(layer)}  # fmt: skip
    assert {m: t for m, t in wrong.items() if t} == {}


def test_no_two_modules_share_a_name():
    """Within the package, and between it and the stage scripts of pipeline/: a name says which
    module it is. A schema module of params/ is named after its block, which is its stage's name."""
    names: dict[str, list[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        if path.name != "__init__.py" and path.parent.name != "params":
            names.setdefault(path.stem, []).append(str(path.relative_to(PACKAGE.parent)))
    for path in (PACKAGE.parents[1] / "pipeline").glob("*.py"):
        names.setdefault(path.stem, []).append(str(path.relative_to(PACKAGE.parents[1])))
    assert {name: paths for name, paths in names.items() if len(paths) > 1} == {}


def test_no_module_over_400_lines_and_no_function_over_80():
    long = {}
    for path in PACKAGE.rglob("*.py"):
        source = path.read_text()
        if len(source.splitlines()) > 400:
            long[module_name(path)] = len(source.splitlines())
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.end_lineno - node.lineno >= 80:
                long[f"{module_name(path)}.{node.name}"] = node.end_lineno - node.lineno + 1
    assert long == {}


def test_one_place_spells_and_parses_a_combination_key():
    """Only world/combinations.py builds ``v{N}_o{M}`` from counts or splits one into them."""
    spelled = re.compile(r'f"v\{[^}]+\}_o\{|split\("_o"\)|\[1:\]\) for part in \w+\.split\("_"\)')
    found = [str(p.relative_to(PACKAGE.parents[1])) for root in (PACKAGE, PACKAGE.parents[1] / "bench",
             PACKAGE.parents[1] / "pipeline") for p in root.rglob("*.py") if spelled.search(p.read_text())]  # fmt: skip
    assert found == ["src/multinav/world/combinations.py"]
