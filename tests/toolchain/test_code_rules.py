"""The project's code rules that a reader would otherwise check by hand: no import cycles
(function-level and type-checking imports included), no function over 80 lines and no
`assert` in production code, no test module importing another, no issue or review
numbers in code, tests or docs."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PRODUCTION = ("calib", "bench", "mjcf")
MAX_FUNCTION_LINES = 80


def _files(*folders: str) -> list[Path]:
    return [p for folder in folders for p in sorted((ROOT / folder).rglob("*.py"))]


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(tree: ast.AST) -> set[str]:
    """Every module an AST imports anywhere (a name imported from a module counts as its
    submodule too, for `from package import module`)."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the directed graph, or None (depth-first search, three colours)."""
    colour = dict.fromkeys(graph, 0)
    path: list[str] = []

    def visit(v: str) -> list[str] | None:
        colour[v] = 1
        path.append(v)
        for w in sorted(graph[v]):
            if colour[w] == 1:
                return [*path[path.index(w) :], w]
            if colour[w] == 0 and (found := visit(w)) is not None:
                return found
        colour[v] = 2
        path.pop()
        return None

    for v in sorted(graph):
        if colour[v] == 0 and (found := visit(v)) is not None:
            return found
    return None


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycles_in_calib_bench_or_mjcf() -> None:
    files = {_module(p): p for p in _files(*PRODUCTION)}
    graph = {
        m: {t for t in _imports(ast.parse(p.read_text(encoding="utf-8"))) if t in files} - {m}
        for m, p in files.items()
    }
    assert sum(len(v) for v in graph.values()) > 300  # the walk sees the imports
    assert _cycle(graph) is None


def test_production_functions_are_short_and_assert_nothing() -> None:
    long, asserts = [], []
    for path in _files(*PRODUCTION):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            where = f"{path.relative_to(ROOT)}:{getattr(node, 'lineno', 0)}"
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert node.end_lineno is not None
                if node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES:
                    long.append(f"{where} {node.name}")
            elif isinstance(node, ast.Assert):
                asserts.append(where)
    assert long == []
    assert asserts == []


def test_no_test_module_imports_another() -> None:
    tests = _files("tests")
    assert len(tests) > 60
    bad = [
        f"{p.relative_to(ROOT)}: {t}"
        for p in tests
        for t in _imports(ast.parse(p.read_text(encoding="utf-8")))
        if t.startswith("tests.") and t.rsplit(".", 1)[-1].startswith("test_")
    ]
    assert bad == []


# An issue's or a review's number, which no reader can look up (this file spells the
# pattern, so it is not scanned).
_REFERENCE = re.compile(r"\bissues? [0-9]|\(issue\b|\breview defects?\b|\bdefects? [0-9]", re.I)


def test_no_issue_or_review_numbers_in_code_tests_or_docs() -> None:
    paths = [*_files(*PRODUCTION, "tests", "benchmarks"), *sorted((ROOT / "docs").glob("*.md"))]
    paths.append(ROOT / "README.md")
    found = [
        f"{p.relative_to(ROOT)}:{n}"
        for p in paths
        if p != Path(__file__).resolve()
        for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), start=1)
        if _REFERENCE.search(line)
    ]
    assert found == []
