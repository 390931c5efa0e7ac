"""The import contracts of pyproject.toml ([tool.importlinter], described in
docs/architecture.md) do catch what they are for: each test breaks a copy of the sources on
purpose and expects its contract to fail. Whether the real tree keeps them is checked once,
by `lint-imports` in scripts/test.sh (the check of record), not here again."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import dynsurf

pytest.importorskip("importlinter", reason="import-linter (a dev dependency) is not installed")

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = REPO / "pyproject.toml"


def _lint_imports(src: Path, *contracts: str) -> subprocess.CompletedProcess[str]:
    """`lint-imports` with the repository's contracts over the `dynsurf` package under `src`."""
    code = "import sys; from importlinter.cli import lint_imports_command as c; sys.exit(c())"
    args = [sys.executable, "-c", code, str(PYPROJECT), "--no-logo", "--no-cache"]
    for c in contracts:
        args += ["--contract", c]
    env = {**os.environ, "PYTHONPATH": str(src)}
    return subprocess.run(args, cwd=src, env=env, capture_output=True, text=True, timeout=120)


def _source_root() -> Path:
    """The folder holding the `dynsurf` package this test run imports."""
    return Path(dynsurf.__file__).resolve().parents[1]


@pytest.fixture()
def src_copy(tmp_path: Path) -> Path:
    """A throwaway copy of the package's Python sources (no assets) to break on purpose."""
    shutil.copytree(
        _source_root() / "dynsurf", tmp_path / "dynsurf",
        ignore=shutil.ignore_patterns("__pycache__", "web"),
    )
    return tmp_path


def _append(path: Path, line: str) -> None:
    path.write_text(path.read_text() + f"\n{line}\n")


def test_an_upward_import_breaks_the_layers(src_copy: Path) -> None:
    _append(src_copy / "dynsurf" / "metrics.py", "from dynsurf.graph import dtw  # noqa")
    r = _lint_imports(src_copy, "layers")
    assert r.returncode != 0
    assert "dynsurf.metrics is not allowed to import dynsurf.graph" in r.stdout


@pytest.mark.slow
def test_view_and_deploy_are_siblings(src_copy: Path) -> None:
    _append(src_copy / "dynsurf" / "view" / "video.py", "import dynsurf.deploy.glb  # noqa")
    r = _lint_imports(src_copy, "layers")
    assert r.returncode != 0
    assert "dynsurf.view is not allowed to import dynsurf.deploy" in r.stdout


@pytest.mark.slow
def test_a_new_top_level_module_must_be_placed_in_a_layer(src_copy: Path) -> None:
    (src_copy / "dynsurf" / "stray.py").write_text('"""Not in any layer."""\n')
    r = _lint_imports(src_copy, "layers")
    assert r.returncode != 0
    assert "stray" in r.stdout + r.stderr


@pytest.mark.slow
def test_a_cycle_inside_a_package_is_caught(src_copy: Path) -> None:
    # synth.blend <- synth.player today; the reverse arrow closes a cycle
    _append(src_copy / "dynsurf" / "synth" / "blend.py", "import dynsurf.synth.player  # noqa")
    r = _lint_imports(src_copy, "no-cycles")
    assert r.returncode != 0
    assert "dynsurf.synth" in r.stdout


@pytest.mark.slow
def test_cli_verbs_do_not_import_each_other(src_copy: Path) -> None:
    _append(src_copy / "dynsurf" / "commands" / "info.py", "import dynsurf.commands.graph  # noqa")
    r = _lint_imports(src_copy, "verbs")
    assert r.returncode != 0
    assert "dynsurf.commands.info is not allowed to import dynsurf.commands.graph" in r.stdout


@pytest.mark.slow
def test_a_private_module_stays_in_its_package(src_copy: Path) -> None:
    _append(src_copy / "dynsurf" / "demo.py", "import dynsurf.commands._options  # noqa")
    r = _lint_imports(src_copy, "private")
    assert r.returncode != 0
    assert "dynsurf.commands._options" in r.stdout


@pytest.mark.slow
def test_codec_families_do_not_import_each_other(src_copy: Path) -> None:
    _append(src_copy / "dynsurf" / "codec" / "pca.py", "import dynsurf.codec.skin.linear  # noqa")
    r = _lint_imports(src_copy, "codecs")
    assert r.returncode != 0
    assert "dynsurf.codec.pca is not allowed to import dynsurf.codec.skin" in r.stdout
