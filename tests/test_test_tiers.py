"""The two test tiers rest on one marker, `slow` (pyproject.toml [tool.pytest.ini_options]):
`pytest -m "not slow"` is the inner loop, the whole suite is CI. A mistyped marker would
silently put a slow test in the fast tier (or the reverse), so an unknown one is an error."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_TESTS = """
import pytest

@pytest.mark.{marker}
def test_marked():
    pass

def test_plain():
    pass
"""


def _run_with_repo_config(tmp_path: Path, marker: str,
                          *args: str) -> subprocess.CompletedProcess[str]:
    """pytest on a marked and a plain throwaway test under the repository's pytest config (its
    markers and addopts), in a fresh process: in this one, whose heap holds the suite's
    imports, an in-process run takes seconds instead of a fraction of one."""
    (tmp_path / "test_two.py").write_text(_TESTS.format(marker=marker))
    cmd = [sys.executable, "-m", "pytest", "-c", str(REPO / "pyproject.toml"),
           "--rootdir", str(tmp_path), "-p", "no:cacheprovider", "-q", *args, str(tmp_path)]
    # the installed plugins have nothing to do with markers; finding them is most of the time
    env = {**os.environ, "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}
    return subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)


def test_an_unknown_marker_is_an_error(tmp_path: Path) -> None:
    r = _run_with_repo_config(tmp_path, "slwo")
    assert r.returncode != 0
    assert "'slwo' not found in `markers` configuration option" in r.stdout + r.stderr


def test_the_fast_tier_leaves_out_exactly_the_slow_tests(tmp_path: Path) -> None:
    r = _run_with_repo_config(tmp_path, "slow", "-m", "not slow")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 passed, 1 deselected" in r.stdout
