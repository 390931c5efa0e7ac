"""docs/architecture.md is the map of the package (issue 17: "it names every module"): each
module under src/dynsurf (every `.py` but `__init__`) is named there, in the package tree
(`graph/ ... build.py ...`, a subfolder's files inside its parentheses: `skin/ (codec.py ...)`)
or anywhere in the doc by its dotted name (`dynsurf.graph.build`, `graph.build`)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "dynsurf"
DOC = ROOT / "docs" / "architecture.md"


def modules() -> set[str]:
    """Every module's path inside the package, e.g. `graph/build.py`."""
    return {p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py")
            if p.name != "__init__.py" and "__pycache__" not in p.parts}


def package_tree(doc: str) -> str:
    """The fenced block under "## Packages" (the tree of `src/dynsurf/`)."""
    section = doc.split("## Packages", 1)[1]
    return section.split("```", 2)[1]


def named_in_tree(tree: str) -> set[str]:
    """The module paths the tree names: a top entry (`  graph/ ...`, two spaces in) scopes
    its text to that folder; `sub/ (...)` scopes the parenthesised text to the subfolder."""
    named: set[str] = set()
    for entry in re.split(r"\n(?=  \S)", tree):
        scope: list[tuple[str, int]] = []  # (folder, paren depth at which it closes)
        depth = 0
        for tok in re.finditer(r"[\w./]+/ *\(|\(|\)|[\w/]+\.py\b|[\w/]+/", entry):
            t = tok.group()
            if t.endswith("("):
                depth += 1
                if t.rstrip(" (").endswith("/"):
                    scope.append((t.rstrip(" ("), depth))
            elif t == ")":
                while scope and scope[-1][1] == depth:
                    scope.pop()
                depth -= 1
            elif t.endswith(".py"):
                named.add("".join(s for s, _ in scope) + t)
            elif not scope and depth == 0:  # the entry's own folder: `graph/`
                scope.append((t, 0))
    return named


def named_dotted(doc: str) -> set[str]:
    """The modules the doc names by dotted name (`dynsurf.graph.build` or `graph.build`)."""
    named = set()
    for m in re.finditer(r"\b(?:dynsurf\.)?([a-z_]\w*(?:\.[a-z_]\w*)+)", doc):
        parts = m.group(1).split(".")  # `graph.build.build_graph` names graph/build.py
        named.update("/".join(parts[:i]) + ".py" for i in range(2, len(parts) + 1))
    return named


def test_the_tree_parser_reads_scopes() -> None:
    tree = ("\n  cli.py   entry\n  codec/   base.py, skin/ (codec.py, mapped.py), mapped.py\n"
            "  data/    dataset.py (Dataset), sample/ (generate.py)\n")
    assert named_in_tree(tree) == {"cli.py", "codec/base.py", "codec/skin/codec.py",
                                   "codec/skin/mapped.py", "codec/mapped.py",
                                   "data/dataset.py", "data/sample/generate.py"}


def test_architecture_doc_names_every_module() -> None:
    doc = DOC.read_text(encoding="utf-8")
    named = named_in_tree(package_tree(doc)) | named_dotted(doc)
    missing = sorted(modules() - named)
    assert not missing, ("docs/architecture.md does not name these modules (add them to the "
                         f"package tree under \"## Packages\"): {', '.join(missing)}")
