"""`view.render_job`, the library call behind `dynsurf render`, on loaded objects: what it
writes and reports, the export read back, and its refusals (real PCA character, low-res
sample)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dynsurf.bundle import load_character
from dynsurf.data.formats import read_sequence
from dynsurf.errors import InputError
from dynsurf.synth.drivers import script_frames
from dynsurf.synth.player import Player
from dynsurf.synth.script import parse_script
from dynsurf.view.render_job import (
    PathRun,
    RenderOptions,
    ScriptRun,
    check_outputs,
    render_character,
)
from tests.synth import conftest as synth_fixtures

pytestmark = pytest.mark.slow

sample_model_and_graph = synth_fixtures.sample_model_and_graph
sample_character = synth_fixtures.sample_character


def test_a_script_renders_and_exports_what_the_player_plays(sample_character, tmp_path):
    ch = load_character(sample_character)
    actions = parse_script("walk 1s, run 1s", ch.motions)
    stages: dict[str, list[int]] = {}

    def progress(stage: str, total: int | None = None):  # noqa: ANN202
        stages[stage] = [0, total or 0]

        def advance(n: int) -> None:
            stages[stage][0] += n
        return advance

    opts = RenderOptions(output=tmp_path / "run.gif", export=tmp_path / "run.npz",
                         size=(32, 24))
    result = render_character(ch, ScriptRun(actions), opts, progress)
    played = list(script_frames(Player(ch, fps=ch.fps, motion="walk"), actions))
    assert result.frames == len(played) == round(2 * ch.fps)
    assert result.size == (32, 24) and result.kind == "gif" and result.fps == ch.fps
    blends = sum(a.state == "play" and b.state == "blend"
                 for a, b in zip(played[:-1], played[1:], strict=True))
    assert result.transitions == blends >= 1 and result.notes == []
    assert stages == {"synthesise": [len(played), 0], "render": [len(played), len(played)]}
    vertices, faces, _ = read_sequence(result.exported)
    np.testing.assert_array_equal(vertices, np.stack([f.vertices for f in played]))
    np.testing.assert_array_equal(faces, ch.faces)


def test_a_path_without_a_motion_follows_in_the_first_that_travels(sample_character,
                                                                   tmp_path):
    ch = load_character(sample_character)
    opts = RenderOptions(export=tmp_path / "path.npz")
    result = render_character(ch, PathRun(np.array([[0.0, 0.0], [1.5, 0.0]])), opts)
    assert result.output is None and result.size is None and result.frames > 0
    vertices, _, _ = read_sequence(result.exported)
    assert len(vertices) == result.frames
    up = "xyz".index(ch.up_axis)
    centre = vertices.mean(axis=1)
    travel = np.delete(centre[-1] - centre[0], up)
    assert np.linalg.norm(travel) > 1.0  # it walked most of the 1.5 long path


def test_odd_mp4_sides_are_rounded_down_and_said(sample_character, tmp_path):
    ch = load_character(sample_character)
    result = render_character(ch, ScriptRun(parse_script("walk 5f", ch.motions)),
                              RenderOptions(output=tmp_path / "odd.mp4", size=(33, 25)))
    assert result.size == (32, 24) and result.frames == 5
    assert result.notes == [" (asked 33x25: H.264 needs even sides)"]


def test_outputs_are_refused_before_any_work(tmp_path):
    with pytest.raises(InputError, match="and/or --export"):
        check_outputs(RenderOptions())
    same = tmp_path / "same.gif"
    with pytest.raises(InputError, match="same path"):
        check_outputs(RenderOptions(output=same, export=same))
    taken = tmp_path / "taken.gif"
    taken.write_bytes(b"GIF89a")
    with pytest.raises(InputError, match="already exists"):
        check_outputs(RenderOptions(output=taken))
    assert check_outputs(RenderOptions(output=taken, overwrite=True)) == "gif"
    assert check_outputs(RenderOptions(export=Path(tmp_path / "x.npz"))) is None
    with pytest.raises(InputError, match="unknown output type"):
        check_outputs(RenderOptions(output=tmp_path / "x.npz"))
