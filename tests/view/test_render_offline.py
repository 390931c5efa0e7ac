"""Offline rendering and export of a synthesised run (real PCA character, low-res sample)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.bundle import load_character
from dynsurf.errors import InputError
from dynsurf.synth.drivers import script_frames
from dynsurf.synth.player import Player
from dynsurf.synth.script import parse_script
from dynsurf.view.offline import interpolation_strip, render_run
from tests.synth import conftest as synth_fixtures

pytestmark = pytest.mark.slow

sample_model_and_graph = synth_fixtures.sample_model_and_graph
sample_character = synth_fixtures.sample_character


def coloured(img: np.ndarray) -> np.ndarray:
    """Pixels of the (saturated) character, not the grey ground / sky."""
    i = img.astype(int)
    return (i.max(axis=2) - i.min(axis=2)) > 25


def test_render_shows_the_character_and_colours_change_at_a_transition(sample_character):
    ch = load_character(sample_character)
    p = Player(ch, motion="walk")
    frames = list(script_frames(p, parse_script("walk 1s, jump 2s", ch.motions)))
    assert len(frames) == 90
    images = list(render_run(ch, frames, p.fps, size=(96, 72)))
    assert len(images) == 90 and images[0].shape == (72, 96, 3)
    walk = next(i for i, f in enumerate(frames) if f.motion == "walk" and f.state == "play")
    jump = max(i for i, f in enumerate(frames) if f.motion == "jump" and f.state == "play")
    blend = [i for i, f in enumerate(frames) if f.state == "blend" and f.source_motion == "walk"]
    assert blend
    for i in (walk, jump, blend[len(blend) // 2]):
        assert coloured(images[i]).mean() > 0.01  # the character is visible
    cw = images[walk][coloured(images[walk])].mean(axis=0)
    cj = images[jump][coloured(images[jump])].mean(axis=0)
    assert cw[2] > cw[0] + 30  # walk: blue
    assert cj[1] > cj[0] + 20 and cj[1] > cj[2] + 20  # jump: green
    mid = blend[len(blend) // 2]
    cb = images[mid][coloured(images[mid])].mean(axis=0)
    a = frames[mid].blend_weight
    assert 0.1 < a < 0.9
    # a blend frame's colour lies between the two motions' colours
    assert min(cw[2], cj[2]) - 15 < cb[2] < max(cw[2], cj[2]) + 15


def test_cli_render_writes_video_and_export_reads_back(sample_character, tmp_path):
    from dynsurf.cli import app
    from dynsurf.data.formats import read_sequence

    out, exp = tmp_path / "run.mp4", tmp_path / "run.npz"
    res = CliRunner().invoke(app, [
        "render", str(sample_character), "--script", "walk 1s, run 0.5s", "-o", str(out),
        "--size", "64x48", "--export", str(exp)])
    assert res.exit_code == 0, res.output
    import imageio.v2 as iio

    reader = iio.get_reader(out)
    assert reader.count_frames() == 45
    assert reader.get_data(0).shape == (48, 64, 3)
    v, f, _ = read_sequence(exp)
    ch = load_character(sample_character)
    assert v.shape == (45, ch.num_vertices, 3) and np.array_equal(f, ch.faces)
    # world coordinates: the character has travelled
    assert np.linalg.norm(v[-1].mean(axis=0) - v[0].mean(axis=0)) > 0.3
    folder = tmp_path / "meshes_obj"
    res = CliRunner().invoke(app, ["render", str(sample_character), "--path", "0,0; 2,0",
                                   "--motion", "walk", "--export", str(folder)])
    assert res.exit_code == 0, res.output
    v2, _, names = read_sequence(folder)
    assert len(names) == len(v2) > 10 and names[0].endswith(".obj")
    assert np.linalg.norm(v2[-1].mean(axis=0)[[0, 2]] - v2[0].mean(axis=0)[[0, 2]]) > 1.0
    res = CliRunner().invoke(app, ["render", str(sample_character), "--script", "fly 2s",
                                   "-o", str(tmp_path / "x.gif")])
    assert res.exit_code != 0 and isinstance(res.exception, InputError)
    assert "walk, run, jump, dance_a" in str(res.exception)
    assert not (tmp_path / "x.gif").exists()


def test_interpolation_strip_goes_from_blue_to_red(sample_character):
    ch = load_character(sample_character)
    img = interpolation_strip(ch, ("walk", 10), ("run", 5), steps=5, size=(300, 90))
    m = coloured(img)
    cols = np.nonzero(m.any(axis=0))[0]
    left = img[:, : cols.min() + 20][m[:, : cols.min() + 20]].mean(axis=0)
    right = img[:, cols.max() - 20:][m[:, cols.max() - 20:]].mean(axis=0)
    assert left[2] > left[0] + 30 and right[0] > right[2] + 30
    with pytest.raises(InputError, match="frames 0..37"):
        interpolation_strip(ch, ("walk", 99), ("run", 0))


def test_writers_are_atomic_and_refuse_to_overwrite(tmp_path):
    import imageio.v3 as iio

    from dynsurf.view.video import write_frames

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (24, 32, 3), dtype=np.uint8) for _ in range(3)]
    assert write_frames(tmp_path / "a.gif", iter(frames), 10) == 3
    assert iio.imread(tmp_path / "a.gif").shape[0] == 3
    assert write_frames(tmp_path / "pngs", iter(frames), 10) == 3
    assert sorted(p.name for p in (tmp_path / "pngs").iterdir()) == [
        "frame_00000.png", "frame_00001.png", "frame_00002.png"]
    assert np.array_equal(iio.imread(tmp_path / "pngs" / "frame_00001.png"), frames[1])
    with pytest.raises(InputError, match="already exists"):
        write_frames(tmp_path / "a.gif", iter(frames), 10)

    def broken():
        yield frames[0]
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_frames(tmp_path / "b.mp4", broken(), 10)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "pngs"]  # no partial file


def test_script_motion_without_duration_plays_one_clip_each_time(sample_character):
    ch = load_character(sample_character)
    frames = list(script_frames(Player(ch, motion="jump"), parse_script("jump, jump",
                                                                        ch.motions)))
    assert {f.motion for f in frames} == {"jump"}
    assert len(frames) == 2 * ch.frames("jump")
    frames = list(script_frames(Player(ch, motion="walk"), parse_script("walk, dance_a",
                                                                        ch.motions)))
    assert frames[0].motion == "walk" and frames[-1].motion == "dance_a"
    assert sum(f.motion == "dance_a" for f in frames) == ch.frames("dance_a")
