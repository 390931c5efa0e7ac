"""The library's front door (issue 17, item 4): `dynsurf` and each package export the
handful of names a library user needs, with `__all__`, loaded on first use; the README's
"Library quickstart" runs as written; nothing inside the package imports the root (which
sits above every layer)."""

from __future__ import annotations

import ast
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

import dynsurf

SRC = Path(dynsurf.__file__).parent
ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["dynsurf", "dynsurf.data", "dynsurf.codec", "dynsurf.model", "dynsurf.graph",
            "dynsurf.rig", "dynsurf.synth", "dynsurf.view", "dynsurf.deploy"]


@pytest.mark.parametrize("package", PACKAGES)
def test_every_exported_name_resolves_to_its_definition(package: str) -> None:
    mod = importlib.import_module(package)
    assert mod.__all__ == sorted(mod.__all__) and len(set(mod.__all__)) == len(mod.__all__)
    for name in mod.__all__:
        value = getattr(mod, name)
        home = getattr(value, "__module__", None)
        if home is not None and name != "__version__":  # a class or function: defined there
            assert getattr(importlib.import_module(home), name) is value, (package, name)
        assert name in dir(mod)
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        _ = mod.no_such_name


def test_import_dynsurf_loads_no_stage() -> None:
    """`import dynsurf` stays cheap: the stages load when a name is first used."""
    code = ("import sys, dynsurf\n"
            "print(sorted(m for m in sys.modules if m.startswith('dynsurf')))\n"
            "dynsurf.Player\n"
            "print('dynsurf.synth.player' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONPATH": str(SRC.parent)})
    loaded, player = out.stdout.splitlines()
    assert loaded == "['dynsurf', 'dynsurf.exports', 'dynsurf.version']"  # no stage
    assert player == "True"


def test_no_module_of_the_package_imports_the_root() -> None:
    """The root is the front door above every layer: a module inside that imported it (to
    read the version, or a front-door name) would make every layer depend on every other
    (the `layers` contract then fails through the root). `from dynsurf import metrics` names
    a submodule, not the root's contents."""
    submodules = {p.stem for p in SRC.glob("*.py")} | {p.name for p in SRC.iterdir()
                                                       if (p / "__init__.py").is_file()}
    found = []
    for path in sorted(SRC.rglob("*.py")):
        if path == SRC / "__init__.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module == "dynsurf":
                found += [f"{path.relative_to(SRC)}:{node.lineno} {a.name}"
                          for a in node.names if a.name not in submodules]
            elif isinstance(node, ast.Import):
                found += [f"{path.relative_to(SRC)}:{node.lineno} import dynsurf"
                          for a in node.names if a.name == "dynsurf"]
    assert found == []


def _quickstart() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Library quickstart", 1)[1].split("\n## ", 1)[0]
    blocks = section.split("```python\n")[1:]
    assert len(blocks) == 1, "the Library quickstart holds one python block"
    return blocks[0].split("```", 1)[0]


@pytest.mark.slow
def test_the_readme_library_quickstart_runs_as_written(tmp_path: Path) -> None:
    code = _quickstart()
    assert 10 <= len(code.strip().splitlines()) <= 20
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(SRC.parent)},
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert lines[0].startswith("alpha ") and lines[0].endswith(" transitions")
    assert int(lines[0].split(", ")[1].split()[0]) > 0
    assert lines[1] == "walk -> run (1229, 3)"  # the request was played, the mesh is whole
    assert lines[2] == "wrote lib/me.glb"
    glb = (tmp_path / "lib" / "me.glb").read_bytes()
    assert glb[:4] == b"glTF" and int.from_bytes(glb[8:12], "little") == len(glb)
    from dynsurf import load_character

    assert load_character(tmp_path / "lib" / "me.character").motions == ["walk", "run"]
