"""Imports follow the data flow: generator → psp → reports; only psp/cli ties all three together."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def python_files(package: str) -> list[Path]:
    return sorted((REPO / package).rglob("*.py"))


@pytest.mark.parametrize("path", python_files("generator"), ids=lambda p: str(p.relative_to(REPO)))
def test_generator_imports_neither_psp_nor_reports(path):
    assert not imported_roots(path) & {"psp", "reports"}


@pytest.mark.parametrize(
    "path",
    [p for p in python_files("psp") if "cli" not in p.relative_to(REPO).parts],
    ids=lambda p: str(p.relative_to(REPO)),
)
def test_psp_library_does_not_import_reports(path):
    assert "reports" not in imported_roots(path)


def test_layering_check_catches_a_violation(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from psp.fm import FM\nimport reports.metrics\n")
    assert imported_roots(bad) == {"psp", "reports"}


# -- the module graph: no cycles, few project imports inside functions ---------------------------------------------

PROJECT = ("generator", "psp", "reports")
# Project imports left inside function bodies in the whole tree: 6 (148 when this test came in, 151 before). Issue 26
# asks for <= 15, each with a one-line `# inner import: <reason>` comment above it; the 6 keep `psp --help` off
# matplotlib (psp/cli/report.py, psp/cli/playtest.py) and psp.workspace / generator.ingest.store off torch. Never
# raise it: a function-level import of the project's own code hides a dependency the module graph below cannot see.
# Optional third-party dependencies (ray, mujoco, torch.distributed, playwright, selenium, myfm) are not project
# modules and are never counted.
INNER_IMPORT_CEILING = 6


def module_name(path: Path, root: Path = REPO) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _targets(node: ast.AST, module: str, is_package: bool, known: set[str]) -> list[str]:
    """The project modules an import statement names (``from pkg import sub`` names pkg.sub when it is a module)."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        if node.level:
            base = module.split(".") if is_package else module.split(".")[:-1]
            base = base[: len(base) - (node.level - 1)]
            parent = ".".join(base + ([node.module] if node.module else []))
        else:
            parent = node.module or ""
        names = [f"{parent}.{alias.name}" if f"{parent}.{alias.name}" in known else parent for alias in node.names]
    return [n for n in names if n.split(".")[0] in PROJECT]


def _function_nodes(tree: ast.AST) -> set[int]:
    """ids of the import statements inside function bodies."""
    inner = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            inner.update(id(n) for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom)))
    return inner


def import_graph(root: Path = REPO, packages=PROJECT) -> tuple[dict[str, set[str]], dict[str, int]]:
    """Module → the project modules it imports at module level; file → project imports inside its functions."""
    files = {module_name(p, root): p for pkg in packages for p in sorted((root / pkg).rglob("*.py"))}
    known = set(files)
    graph, inner = {}, {}
    for mod, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        in_fn = _function_nodes(tree)
        graph[mod] = set()
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            targets = _targets(node, mod, path.name == "__init__.py", known)
            if id(node) in in_fn:
                if targets:
                    key = str(path.relative_to(root))
                    inner[key] = inner.get(key, 0) + 1
            else:
                graph[mod].update(t for t in targets if t in known and t != mod)
    return graph, inner


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, out, counter = {}, {}, set(), [], [], [0]
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter[0]
                    counter[0] += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    comp.append(m)
                    if m == node:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_no_import_cycle_between_project_modules():
    graph, _ = import_graph()
    assert cycles(graph) == []


def test_project_imports_inside_functions_stay_under_the_ceiling():
    _, inner = import_graph()
    report = "\n".join(f"{n:4d}  {f}" for f, n in sorted(inner.items(), key=lambda kv: -kv[1]))
    assert sum(inner.values()) <= INNER_IMPORT_CEILING, f"project imports inside functions, per file:\n{report}"


def test_the_graph_checks_catch_a_cycle_and_an_inner_import(tmp_path):
    pkg = tmp_path / "generator"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from generator import b\n")
    (pkg / "b.py").write_text("from .a import thing\n\ndef f():\n    from generator.c import x\n    import json\n")
    (pkg / "c.py").write_text("import numpy\n")
    graph, inner = import_graph(tmp_path, ("generator",))
    assert graph["generator.a"] == {"generator.b"} and graph["generator.b"] == {"generator.a"}
    assert cycles(graph) == [["generator.a", "generator.b"]]
    assert inner == {str(Path("generator") / "b.py"): 1}
    (pkg / "b.py").write_text("import generator.c\n")
    assert cycles(import_graph(tmp_path, ("generator",))[0]) == []


def _all_imports(path: Path) -> set[str]:
    """Every module an import statement in ``path`` names, at module top or inside functions (absolute form)."""
    mod = module_name(path)
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.update(_targets(node, mod, path.name == "__init__.py", set()))
    return out


@pytest.mark.parametrize("path", python_files("generator/physics"), ids=lambda p: str(p.relative_to(REPO)))
def test_physics_sits_below_the_world(path):
    """The world's motion model uses the body's arm, so physics may not import the world, not even in a function."""
    assert not {m for m in _all_imports(path) if m == "generator.world" or m.startswith("generator.world.")}


def _defined_at(name: str, kind: type) -> list[str]:
    """Files that define ``name`` at module level (an assignment for ast.Assign, a function for ast.FunctionDef)."""
    out = []
    for pkg in PROJECT:
        for p in python_files(pkg):
            for node in ast.parse(p.read_text(encoding="utf-8")).body:
                if kind is ast.Assign and isinstance(node, ast.Assign):
                    hit = any(isinstance(t, ast.Name) and t.id == name for t in node.targets)
                else:
                    hit = isinstance(node, kind) and getattr(node, "name", None) == name
                if hit:
                    out.append(str(p.relative_to(REPO)))
    return out


@pytest.mark.parametrize(
    "name, kind, home",
    [
        ("DIRECTION_ANGLE", ast.Assign, "generator/beatmap/types.py"),
        ("direction_angle", ast.FunctionDef, "generator/beatmap/types.py"),
        ("WORLD_VERSION", ast.Assign, "generator/world/version.py"),
        ("height_offset", ast.FunctionDef, "generator/torchsaber/placement.py"),
    ],
)
def test_small_rules_have_one_home(name, kind, home):
    assert _defined_at(name, kind) == [str(Path(home))]


# -- function length -----------------------------------------------------------------------------------------------

MAX_FUNCTION_LINES = 80
LENGTH_ROOTS = ("generator", "psp", "reports", "benchmarks", "tests")
LENGTH_EXCLUDED = ("benchmarks/history",)  # frozen scripts of past results
# Functions still over the limit, as "path:name"; being split, never to grow. Remove an entry once it fits.
LONG_FUNCTION_ALLOWLIST: set[str] = set()


def long_functions(root: Path = REPO, roots=LENGTH_ROOTS, limit: int = MAX_FUNCTION_LINES) -> dict[str, int]:
    """Every function or method longer than ``limit`` lines (end_lineno − lineno + 1): ``path:name`` → lines."""
    out = {}
    for top in roots:
        for path in sorted((root / top).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            if any(rel == ex or rel.startswith(ex + "/") for ex in LENGTH_EXCLUDED):
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > limit:
                        out[f"{rel}:{node.name}"] = lines
    return out


def test_no_function_is_longer_than_80_lines():
    """Short functions named for their step: a long one hides several steps. Split it along them."""
    found = long_functions()
    new = {k: v for k, v in found.items() if k not in LONG_FUNCTION_ALLOWLIST}
    assert not new, "functions over 80 lines:\n" + "\n".join(f"{v:4d}  {k}" for k, v in sorted(new.items()))


def test_the_length_check_catches_a_long_function(tmp_path):
    """A method of 81 lines is caught, one of 80 is not, and benchmarks/history is never read."""
    pkg = tmp_path / "psp"
    pkg.mkdir()
    lines = lambda n, indent: "".join(f"{indent}x{i} = {i}\n" for i in range(n))  # noqa: E731
    fits, long = lines(79, "        "), lines(80, "        ")
    (pkg / "a.py").write_text(f"class C:\n    def fits(self):\n{fits}\n    def long(self):\n{long}")
    (tmp_path / "benchmarks" / "history").mkdir(parents=True)
    (tmp_path / "benchmarks" / "history" / "old.py").write_text(f"def old():\n{lines(100, '    ')}")
    assert long_functions(tmp_path, ("psp", "benchmarks")) == {"psp/a.py:long": 81}
