"""Every public function of src/dynsurf that takes or returns an ndarray gives the array
shapes in its docstring, e.g. "frames `(T, N, 3)` float32" or "`(N,)`" (common.md rule).

Public: a module-level function or a method of a module-level class, neither name starting
with `_` (dunders excluded), in a module whose path has no `_`-prefixed part. An array
function: a parameter or the return annotated with `np.ndarray` / `NDArray` (also inside
`tuple[...]`, `dict[...]`, `| None`). A shape: a parenthesised, comma-separated list of sizes
with at least one comma, such as `(T, N, 3)`, `(N,)`, `(K, 3, 4)`, `(T - 1, d)`.

`ALLOWED` lists the offenders of the day this check was written, by module; the check fails on
any offender not listed, and on any listed one that is fixed or gone (delete it from the list).
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "dynsurf"

_ARRAY = re.compile(r"\b(ndarray|NDArray)\b")
_SIZE = r"[A-Za-z0-9_.]+(?:\s*[-+*/]\s*[A-Za-z0-9_.]+)*|\.\.\.|…"
SHAPE = re.compile(rf"\(\s*(?:{_SIZE})\s*,(?:\s*(?:{_SIZE})\s*,)*\s*(?:{_SIZE})?\s*\)")


@dataclass(frozen=True)
class ArrayFunction:
    module: str  # dotted, e.g. "dynsurf.graph.dtw"
    qualname: str  # "func" or "Class.method"
    line: int
    has_shape: bool


def _mentions_array(node: ast.expr | None) -> bool:
    return node is not None and bool(_ARRAY.search(ast.unparse(node)))


def _is_array_function(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    a = fn.args
    params = [*a.posonlyargs, *a.args, *a.kwonlyargs, a.vararg, a.kwarg]
    return _mentions_array(fn.returns) or any(
        p is not None and _mentions_array(p.annotation) for p in params
    )


def _public(name: str) -> bool:
    return not name.startswith("_")


def module_name(path: Path, root: Path = SRC) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def array_functions(path: Path, root: Path = SRC) -> list[ArrayFunction]:
    """The public array functions of one source file (under the import root `root`), with
    whether each docstring gives a shape."""
    tree = ast.parse(path.read_text(), filename=str(path))
    mod = module_name(path, root)
    found: list[ArrayFunction] = []

    def visit(fn: ast.FunctionDef | ast.AsyncFunctionDef, qualname: str) -> None:
        overload = any(isinstance(d, ast.Name) and d.id == "overload" or
                       isinstance(d, ast.Attribute) and d.attr == "overload"
                       for d in fn.decorator_list)
        if overload:  # typing stubs: the implementation below carries the docstring
            return
        if _public(fn.name) and _is_array_function(fn):
            doc = ast.get_docstring(fn) or ""
            found.append(ArrayFunction(mod, qualname, fn.lineno, bool(SHAPE.search(doc))))

    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            visit(node, node.name)
        elif isinstance(node, ast.ClassDef) and _public(node.name):
            for item in node.body:
                if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef):
                    visit(item, f"{node.name}.{item.name}")
    return found


def all_array_functions() -> list[ArrayFunction]:
    out: list[ArrayFunction] = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).parts
        if any(p.startswith("_") and p != "__init__.py" for p in rel):
            continue
        out += array_functions(path)
    return out


# Offenders by module: none left (2026-12-16). Keep it empty.
ALLOWED: dict[str, set[str]] = {}


def _offenders() -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for f in all_array_functions():
        if not f.has_shape:
            out.setdefault(f.module, set()).add(f.qualname)
    return out


def test_the_shape_pattern() -> None:
    for good in ["`(T, N, 3)` float32", "(N,)", "(K, 3, 4)", "(T - 1, d)", "(H, W) bool",
                 "(..., 3)", "(2 * K,)"]:
        assert SHAPE.search(good), good
    for bad in ["no shape here", "(see docs/graph.md)", "(N)", "f(x)", "()"]:
        assert not SHAPE.search(bad), bad


def test_the_scan_finds_array_functions(tmp_path: Path) -> None:
    src = tmp_path / "src" / "dynsurf"
    src.mkdir(parents=True)
    (src / "m.py").write_text(
        "import numpy as np\n"
        "def shaped(x: np.ndarray) -> float:\n    '''x `(N, 3)` float32.'''\n"
        "def bare(x: np.ndarray | None) -> float:\n    '''x: an array.'''\n"
        "def returns() -> tuple[np.ndarray, int]:\n    ...\n"
        "def scalar(x: float) -> float:\n    ...\n"
        "def _private(x: np.ndarray) -> None:\n    ...\n"
        "class C:\n"
        "    def method(self, *, z: 'np.ndarray') -> None:\n        '''z (d,).'''\n"
        "    def other(self) -> dict[str, np.ndarray]:\n        '''Arrays by name.'''\n"
    )
    fs = array_functions(src / "m.py", tmp_path / "src")
    assert {f.module for f in fs} == {"dynsurf.m"}
    found = {f.qualname: f.has_shape for f in fs}
    assert found == {"shaped": True, "bare": False, "returns": False, "C.method": True,
                     "C.other": False}


@pytest.mark.slow
def test_no_new_array_function_without_shapes() -> None:
    offenders = _offenders()
    new = {m: sorted(q - ALLOWED.get(m, set())) for m, q in offenders.items()}
    new = {m: q for m, q in new.items() if q}
    assert not new, (
        "public functions taking or returning an ndarray must give the shapes in their "
        "docstring, e.g. 'frames `(T, N, 3)` float32':\n"
        + "\n".join(f"  {m}: {', '.join(q)}" for m, q in sorted(new.items()))
    )


@pytest.mark.slow
def test_allow_list_only_holds_todays_offenders() -> None:
    offenders = _offenders()
    stale = {m: sorted(q - offenders.get(m, set())) for m, q in ALLOWED.items()}
    stale = {m: q for m, q in stale.items() if q}
    assert not stale, (
        "fixed or gone: delete these from ALLOWED in tests/test_docstring_shapes.py:\n"
        + "\n".join(f"  {m}: {', '.join(q)}" for m, q in sorted(stale.items()))
    )


if __name__ == "__main__":  # coverage today: python tests/test_docstring_shapes.py
    fs = all_array_functions()
    shaped = sum(f.has_shape for f in fs)
    pct = 100 * shaped / len(fs)
    print(f"{shaped} of {len(fs)} public array functions give shapes ({pct:.0f} %)")
    for m, q in sorted(_offenders().items()):
        print(f"    {m!r}: {{{', '.join(repr(x) for x in sorted(q))}}},")
