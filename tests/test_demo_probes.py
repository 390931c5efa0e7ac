"""`demo --headless` refuses a video script it could never render before building anything
(the script was only read after sampling, training and bundling: minutes of work lost)."""

from __future__ import annotations

from pathlib import Path

import pytest

from dynsurf.demo import DemoConfig, run_demo
from dynsurf.errors import InputError


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"script": "walk 2s, nope 1s"}, "unknown motion 'nope'"),
    ({"script": "walk 2s,, run"}, "script action 2"),
    ({"script": "walk 99999s"}, "more than the 600 s"),
    # the default script shows jump and dance_a, which these clips lack
    ({"clips": "walk,run"}, "unknown motion 'jump'"),
])
def test_a_bad_video_script_is_refused_before_any_stage(tmp_path: Path, kwargs, message):
    out = tmp_path / "demo"
    with pytest.raises(InputError, match=message):
        run_demo(DemoConfig(out=out, quick=True, headless=True, **kwargs))
    assert not out.exists()


def test_without_headless_the_script_is_not_needed(tmp_path: Path):
    c = DemoConfig(out=tmp_path / "d", quick=True, clips="walk,run").resolved()
    assert c.clips == "walk,run"


@pytest.mark.parametrize("args", [["--script", "walk 1s"], ["--size", "320x240"]])
def test_video_options_without_headless_are_refused_not_ignored(tmp_path: Path, args):
    from typer.testing import CliRunner

    from dynsurf.cli import app

    out = tmp_path / "demo"
    res = CliRunner().invoke(app, ["demo", "--quick", "--out", str(out), *args])
    assert res.exit_code != 0 and isinstance(res.exception, InputError), res.output
    assert "--headless" in str(res.exception)
    assert not out.exists()
