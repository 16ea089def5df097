"""The house: every module of the pipeline imports only its own layer or the layers below
it (cli, batch -> run (the stage table and the clamps search around it) -> output -> design -> join -> search -> mesh -> core; the design
stage's re-check of every placement from the meshes is design -> mesh, with the flow),
there is no import cycle, every SQL file but a macro file creates the table it is
named after, and the test files the suite schedules first exist."""
import ast
import re
from pathlib import Path

import pytest

from pipeline.core import sql

PIPELINE = Path(__file__).resolve().parent.parent / "pipeline"
# lowest first; a module may import its own layer and any layer before it
LAYERS = ["core", "mesh", "search", "join", "design", "output", "run", "top"]
TOP = {"cli", "batch", "cluster", "__main__", "__init__"}
RUN = {"run", "clamps_search"}       # the stage table, and the clamps search that runs it once per n


def _module(path):
    rel = path.relative_to(PIPELINE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _layer(module):
    parts = module.split(".")
    if len(parts) == 1:
        return "top"
    if parts[1] in LAYERS:
        return parts[1]
    return "run" if parts[1] in RUN else "top"


def _imports(path):
    """Every pipeline module ``path`` imports (module level or in a function)."""
    module = _module(path)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("pipeline"):
                continue
            for alias in node.names:
                candidate = f"{target}.{alias.name}"
                out.add(candidate if (PIPELINE.parent / candidate.replace(".", "/")).with_suffix(".py").exists()
                        or (PIPELINE.parent / candidate.replace(".", "/")).is_dir() else target)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("pipeline")}
    return out - {module, "pipeline"}


MODULES = {_module(p): p for p in sorted(PIPELINE.rglob("*.py"))}
GRAPH = {m: {t for t in _imports(p) if t in MODULES} for m, p in MODULES.items()}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_flow_one_way(module):
    mine = LAYERS.index(_layer(module))
    against = [t for t in GRAPH[module] if LAYERS.index(_layer(t)) > mine]
    assert not against, f"{module} ({_layer(module)}) imports {against}, a later layer"


def test_no_import_cycle():
    state = {}

    def visit(m, path):
        state[m] = "open"
        for t in GRAPH[m]:
            if state.get(t) == "open":
                raise AssertionError("import cycle: " + " -> ".join(path + [m, t]))
            if t not in state:
                visit(t, path + [m])
        state[m] = "done"

    for m in MODULES:
        if m not in state:
            visit(m, [])


def test_the_layers_are_the_packages():
    assert {p.name for p in PIPELINE.iterdir() if p.is_dir() and (p / "__init__.py").exists()} == \
        set(LAYERS) - {"run", "top"}
    top = {p.stem for p in PIPELINE.glob("*.py")}
    assert top == TOP | RUN, f"modules at the top of pipeline/: {sorted(top)}"


SQL_FILES = sorted(p for p in sql.SQL_DIR.rglob("*.sql") if not p.name.endswith("_macros.sql"))


@pytest.mark.parametrize("path", SQL_FILES, ids=lambda p: str(p.relative_to(sql.SQL_DIR)))
def test_every_sql_file_names_the_table_it_creates(path):
    """Its header's first line names it (``-- stage, step N, <table>:``), it is one select
    (``sql.materialise`` creates the table), and no other file creates that table."""
    name = str(path.relative_to(sql.SQL_DIR).with_suffix(""))
    table = sql.table_of(name)
    text = path.read_text()
    assert re.match(rf"^--[^\n]*\b{table}( \([^)]*\))?:", text), f"{name}: the header does not name table {table}"
    body = "\n".join(ln for ln in text.splitlines() if not ln.strip().startswith("--"))
    assert ";" not in body and not re.search(r"\bcreate\b", body, re.I), f"{name}: one select, no create"
    assert [sql.table_of(str(p.relative_to(sql.SQL_DIR).with_suffix(""))) for p in SQL_FILES].count(table) == 1


def test_the_longest_test_files_named_first_exist():
    """conftest.LONGEST_FIRST schedules the suite; a renamed file would silently drop out."""
    from conftest import LONGEST_FIRST

    tests = Path(__file__).resolve().parent
    assert [name for name, _ in LONGEST_FIRST if not (tests / name).is_file()] == []
    seconds = [s for _, s in LONGEST_FIRST]
    assert seconds == sorted(seconds, reverse=True), "LONGEST_FIRST is ordered by its seconds"
