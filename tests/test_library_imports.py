"""The library never imports the command line: no module outside `dynsurf.cli` and
`dynsurf.commands` imports either, not even lazily inside a function (model/report.py took
`error_scale` from commands/train.py)."""

from __future__ import annotations

import ast
from pathlib import Path

import dynsurf

SRC = Path(dynsurf.__file__).parent


def _imported(tree: ast.AST) -> list[tuple[int, str]]:
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out += [(node.lineno, node.module)]
            if node.module == "dynsurf":
                out += [(node.lineno, f"dynsurf.{a.name}") for a in node.names]
    return out


def test_no_library_module_imports_the_cli():
    upward = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC)
        if rel.parts[0] in ("commands", "cli.py"):
            continue
        for line, name in _imported(ast.parse(path.read_text(), str(path))):
            if name.split(".")[:2] in (["dynsurf", "commands"], ["dynsurf", "cli"]):
                upward.append(f"{rel}:{line} imports {name}")
    assert upward == []
