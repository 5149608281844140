"""A newcomer can find where things live: no module of study/, vosa/ or analysis/ over ``MAX_MODULE_LINES``
lines and no function (or method) over ``MAX_FUNCTION_LINES`` lines, its docstring not counted.

A module that grows past the limit holds more than one idea (split it by the question a reader comes with);
a function that does, more than one step (extract the steps, with names that say what they are).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("study", "vosa", "analysis")
MAX_MODULE_LINES = 800
MAX_FUNCTION_LINES = 100

# Nothing belongs here: a new long module or function is split, not listed. (Empty since the simulated
# participant became study/simulated/ and the Kinova world was split.)
EXEMPT: set[str] = set()


def _modules() -> list[Path]:
    return sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py"))


def _function_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """The lines from ``def`` (its decorators excluded) to the last line of the body, less the docstring's."""
    lines = (node.end_lineno or node.lineno) - node.lineno + 1
    first = node.body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        lines -= (first.end_lineno or first.lineno) - first.lineno + 1
    return lines


def long_modules(paths: list[Path], root: Path = ROOT) -> list[str]:
    """"path: N lines" (relative to ``root``) for each module over ``MAX_MODULE_LINES`` lines."""
    out = []
    for path in paths:
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_MODULE_LINES:
            out.append(f"{path.relative_to(root).as_posix()}: {n} lines")
    return out


def long_functions(paths: list[Path], root: Path = ROOT) -> list[str]:
    """"path:line name: N lines" (relative to ``root``) for each function or method over ``MAX_FUNCTION_LINES``
    lines (docstring excluded), nested ones too."""
    out = []
    for path in paths:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = _function_lines(node)
                if n > MAX_FUNCTION_LINES:
                    out.append(f"{path.relative_to(root).as_posix()}:{node.lineno} {node.name}: {n} lines")
    return out


def _checked() -> list[Path]:
    return [p for p in _modules() if p.relative_to(ROOT).as_posix() not in EXEMPT]


def test_no_module_over_the_limit() -> None:
    assert long_modules(_checked()) == [], f"modules over {MAX_MODULE_LINES} lines: split them by idea"


def test_no_function_over_the_limit() -> None:
    assert long_functions(_checked()) == [], f"functions over {MAX_FUNCTION_LINES} lines: extract their steps"


def test_the_exemptions_still_exist() -> None:
    # An entry whose module is gone (split, renamed) must leave the list with it.
    assert all((ROOT / rel).is_file() for rel in EXEMPT), sorted(rel for rel in EXEMPT if not (ROOT / rel).is_file())


def test_the_checks_catch_a_long_module_and_a_long_function(tmp_path: Path) -> None:
    def statements(indent: str) -> str:
        return "".join(f"{indent}x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES - 1))

    docstring = '    """A docstring\n    of two lines, not counted."""\n'
    # At the limit: the def line and 99 statements (a decorator does not count). Over it: a method with one more.
    (tmp_path / "at_limit.py").write_text(f"@staticmethod\ndef f():\n{docstring}{statements('    ')}", encoding="utf-8")
    (tmp_path / "over.py").write_text(f"class C:\n    def g(self):\n{statements('        ')}        y = 0\n",
                                      encoding="utf-8")
    (tmp_path / "big.py").write_text("x = 1\n" * (MAX_MODULE_LINES + 1), encoding="utf-8")
    (tmp_path / "small.py").write_text("x = 1\n" * MAX_MODULE_LINES, encoding="utf-8")
    paths = sorted(tmp_path.glob("*.py"))
    assert long_functions(paths, tmp_path) == [f"over.py:2 g: {MAX_FUNCTION_LINES + 1} lines"]
    assert long_modules(paths, tmp_path) == [f"big.py: {MAX_MODULE_LINES + 1} lines"]
