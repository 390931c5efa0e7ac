"""The two test tiers rest on one marker, `slow` (pyproject.toml [tool.pytest.ini_options]):
`pytest -m "not slow"` is the inner loop, the whole suite is CI. A mistyped marker would
silently put a slow test in the fast tier (or the reverse), so an unknown one is an error."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _no_plugin_scan(monkeypatch: pytest.MonkeyPatch) -> None:
    """The installed plugins have nothing to do with markers; finding them is most of the time."""
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")


_TEST = """
import pytest

@pytest.mark.{marker}
def test_marked():
    pass
"""


def _run_with_repo_config(pytester: pytest.Pytester, marker: str, *args: str) -> pytest.RunResult:
    """pytest (in this process) on one throwaway test marked `marker`, under the repository's
    pytest config (its markers and addopts)."""
    pytester.makepyfile(test_one=_TEST.format(marker=marker))
    return pytester.runpytest_inprocess("-c", str(REPO / "pyproject.toml"),
                                        "--rootdir", str(pytester.path), *args)


def test_an_unknown_marker_is_an_error(pytester: pytest.Pytester) -> None:
    r = _run_with_repo_config(pytester, "slwo")
    assert r.ret != 0
    assert "'slwo' not found in `markers` configuration option" in r.stdout.str() + r.stderr.str()


def test_the_slow_marker_is_known_and_left_out_of_the_fast_tier(pytester: pytest.Pytester) -> None:
    _run_with_repo_config(pytester, "slow").assert_outcomes(passed=1)
    fast = _run_with_repo_config(pytester, "slow", "-m", "not slow")
    fast.assert_outcomes(deselected=1)
    assert fast.ret == pytest.ExitCode.NO_TESTS_COLLECTED
