"""`render` bounds and files: streamed with bounded memory, absurd inputs refused, GIF delays
summing to the exact duration (read back with Pillow), MP4 with its moov atom first, the
real size reported, the umask's file mode (real PCA character, low-res sample)."""

from __future__ import annotations

import os
import struct
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.errors import InputError
from tests.synth import conftest as synth_fixtures

pytestmark = pytest.mark.slow

sample_model_and_graph = synth_fixtures.sample_model_and_graph
sample_character = synth_fixtures.sample_character


def render(character: Path, *args: str) -> tuple[int, str, BaseException | None]:
    res = CliRunner().invoke(app, ["render", str(character), *args])  # errors: res.exception
    return res.exit_code, res.output, res.exception


def mp4_top_level_atoms(path: Path) -> list[str]:
    """Box types at the top level of an ISO-BMFF file, in file order."""
    data = path.read_bytes()
    atoms, i = [], 0
    while i + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[i:i + 8])
        if size == 1:  # 64-bit size follows
            size = struct.unpack(">Q", data[i + 8:i + 16])[0]
        elif size == 0:  # to the end of the file
            size = len(data) - i
        assert size >= 8, f"bad box size {size} at {i}"
        atoms.append(kind.decode("latin-1"))
        i += size
    assert i == len(data), "the boxes do not tile the file"
    return atoms


def gif_delays_ms(path: Path) -> list[int]:
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return [int(f.info["duration"]) for f in ImageSequence.Iterator(im)]


def test_gif_delays_sum_to_the_exact_duration(sample_character, tmp_path):
    for fps, seconds in ((30, 3), (50, 2), (24, 1.5)):
        out = tmp_path / f"run{fps}.gif"
        code, output, exc = render(sample_character, "--script", f"walk {seconds}s", "-o",
                                   str(out), "--size", "32x24", "--fps", str(fps))
        assert code == 0, output
        delays = gif_delays_ms(out)
        assert sum(delays) == round(seconds * 1000), (fps, delays[:8])
        assert min(delays) >= 20  # browsers stretch delays under 2 cs
        if fps == 30:
            assert sorted(set(delays)) == [30, 40]  # 3, 3, 4 cs alternate


def test_gif_over_50_fps_is_refused_clearly(sample_character, tmp_path):
    code, _, exc = render(sample_character, "--script", "walk 1s", "-o",
                          str(tmp_path / "fast.gif"), "--size", "32x24", "--fps", "60")
    assert code != 0 and isinstance(exc, InputError)
    assert "at most 50 fps" in str(exc) and "60" in str(exc)
    assert not (tmp_path / "fast.gif").exists()


def test_mp4_has_moov_before_mdat_and_the_real_size_is_reported(sample_character, tmp_path):
    out = tmp_path / "odd.mp4"
    code, output, _ = render(sample_character, "--script", "walk 1s", "-o", str(out),
                             "--size", "161x121")
    assert code == 0, output
    atoms = mp4_top_level_atoms(out)
    assert "moov" in atoms and "mdat" in atoms
    assert atoms.index("moov") < atoms.index("mdat"), atoms
    import imageio_ffmpeg

    gen = imageio_ffmpeg.read_frames(str(out))
    meta = next(gen)
    gen.close()
    assert tuple(meta["size"]) == (160, 120)
    assert "160x120" in output and "161x121: H.264 needs even sides" in output
    out2 = tmp_path / "even.mp4"
    code, output, _ = render(sample_character, "--script", "walk 1s", "-o", str(out2),
                             "--size", "160x120")
    assert code == 0 and ", 160x120, " in output and "asked" not in output


def test_rendered_files_follow_the_umask(sample_character, tmp_path):
    mask = os.umask(0)
    os.umask(mask)
    want = 0o666 & ~mask
    for name in ("a.mp4", "a.gif", "a.png"):
        code, output, _ = render(sample_character, "--script", "walk 0.5s", "-o",
                                 str(tmp_path / name), "--size", "32x24")
        assert code == 0, output
        assert (tmp_path / name).stat().st_mode & 0o777 == want, name


@pytest.mark.parametrize("args, message", [
    (["--fps", "0"], "--fps must be between 1 and 240, got 0"),
    (["--fps", "-5"], "--fps must be between 1 and 240"),
    (["--fps", "nan"], "--fps must be between 1 and 240, got nan"),
    (["--fps", "inf"], "--fps must be between 1 and 240"),
    (["--fps", "1e7"], "--fps must be between 1 and 240"),
    (["--size", "100000x100"], "sides must be between 16 and 3840"),
    (["--size", "3840x3840"], "at most 3840x2160 in all"),
])
def test_absurd_render_options_are_refused(sample_character, tmp_path, args, message):
    out = tmp_path / "x.mp4"
    code, _, exc = render(sample_character, "--script", "walk 1s", "-o", str(out), *args)
    assert code != 0 and isinstance(exc, InputError), exc
    assert message in str(exc)
    assert not out.exists()


def test_overlong_script_and_strip_are_refused_before_any_work(sample_character, tmp_path):
    code, _, exc = render(sample_character, "--script", "walk 99999s", "-o",
                          str(tmp_path / "x.mp4"))
    assert code != 0 and isinstance(exc, InputError)
    assert "99999 s, more than the 600 s" in str(exc)
    code, _, exc = render(sample_character, "--interpolate", "walk:run", "--steps", "100000",
                          "-o", str(tmp_path / "s.png"))
    assert code != 0 and "--steps must be between 2 and 64" in str(exc)


def test_a_run_past_the_cap_is_stopped():
    """A path or script whose length is only known while playing stops at the cap."""
    from dynsurf.synth.drivers import limit_frames

    endless = iter(int, 1)  # never ends
    with pytest.raises(InputError, match="longer than 600 s"):
        for _ in limit_frames(endless, 2.0):  # type: ignore[arg-type]
            pass
    assert len(list(limit_frames(iter(range(1200)), 2.0))) == 1200  # exactly the cap passes


def _render_peak_bytes(character: Path, out: Path, seconds: float) -> int:
    tracemalloc.start()
    try:
        code, output, _ = render(character, "--script", f"walk {seconds}s", "-o", str(out),
                                 "--size", "32x24", "--overwrite")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 0, output
    return peak


def test_long_render_memory_stays_bounded(sample_character, tmp_path):
    """Ten times the frames must not need more memory: frames are streamed, not kept (a
    correctness bound, generous: the streamed render grows by a few kB; keeping the 216 extra
    frames, as render did before, adds 2.7 MB)."""
    out = tmp_path / "m.mp4"
    _render_peak_bytes(sample_character, out, 0.5)  # warm caches and imports
    short = _render_peak_bytes(sample_character, out, 0.8)
    long = _render_peak_bytes(sample_character, out, 8)
    assert long - short < 1_500_000, (short, long)


def test_streamed_render_matches_the_in_memory_one(sample_character):
    """The two-pass render (survey, then replay) draws exactly what rendering a kept list of
    frames draws."""
    from dynsurf.bundle import load_character
    from dynsurf.synth.drivers import script_frames
    from dynsurf.synth.player import Player
    from dynsurf.synth.script import parse_script
    from dynsurf.view.offline import (
        Surveyor,
        make_renderer,
        render_frames,
        render_run,
        replayed,
        track_from_survey,
    )

    ch = load_character(sample_character)
    actions = parse_script("walk 1s, run 1s", ch.motions)

    def run():  # noqa: ANN202
        return script_frames(Player(ch, motion="walk"), actions)

    kept = list(run())
    expected = list(render_run(ch, kept, ch.fps, size=(40, 30)))
    r = make_renderer(ch, (40, 30))
    s = Surveyor(r)
    for f in run():
        s.add(f)
    survey = s.survey()
    got = list(render_frames(ch, r, track_from_survey(survey, ch.fps), replayed(run(), survey, r)))
    assert len(got) == len(expected) == 60
    assert all(np.array_equal(a, b) for a, b in zip(got, expected, strict=True))


def test_gif_writer_times_frames_exactly_without_a_frame_count(tmp_path):
    """The library writer, given a bare iterator (no count), still alternates delays."""
    from dynsurf.view.video import gif_delays_cs, write_frames

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (16, 16, 3), dtype=np.uint8) for _ in range(45)]
    assert write_frames(tmp_path / "a.gif", iter(frames), 30) == 45
    delays = gif_delays_ms(tmp_path / "a.gif")
    assert len(delays) == 45 and sum(delays) == 1500
    assert delays == [10 * d for d in gif_delays_cs(45, 30)]
    assert gif_delays_cs(6, 30) == [3, 4, 3, 3, 4, 3]


def test_existing_outputs_are_refused_before_any_work(sample_character, tmp_path):
    for target in ("-o", "--export"):
        existing = tmp_path / ("old.mp4" if target == "-o" else "old.npz")
        existing.write_bytes(b"keep me")
        other = ["--export", str(tmp_path / "n.npz")] if target == "-o" else \
            ["-o", str(tmp_path / "n.mp4")]
        code, _, exc = render(sample_character, "--script", "walk 1s", target, str(existing),
                              *other)
        assert code != 0 and isinstance(exc, InputError)
        assert str(exc) == f"{existing}: already exists (use --overwrite to replace it)"
        assert existing.read_bytes() == b"keep me"
        assert not (tmp_path / "n.npz").exists() and not (tmp_path / "n.mp4").exists()


def test_renderer_refuses_bad_input_with_dynsurf_errors():
    """A corrupt up axis or a tiny image is a one-line CLI error, not a ValueError trace."""
    from dynsurf.view.render import Renderer

    faces = np.array([[0, 1, 2]])
    with pytest.raises(InputError, match="up axis must be x, y or z, got 'w'"):
        Renderer(faces, 3, 64, 48, up_axis="w")
    with pytest.raises(InputError, match="image size 8x8 is too small"):
        Renderer(faces, 3, 8, 8)


def test_a_60_fps_character_makes_a_50_fps_gif_by_default(tmp_path):
    """Without --fps, a GIF of a character faster than 50 fps is synthesised at 50 fps (the
    Player resamples) and says so; asking for 60 explicitly is refused (above)."""
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.sample.generate import build_sample
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    ds = build_sample(tmp_path / "ds", clips="walk", resolution="low", fps=60.0)
    model = train_model(ds, tmp_path / "model", codec_name="pca",
                        config=FitConfig(latent_dim=8))
    save_graph(build_graph(open_input(model)).graph, tmp_path / "graph")
    char = build_bundle(model, tmp_path / "graph", tmp_path / "char")
    out = tmp_path / "walk.gif"
    code, output, _ = render(char, "--script", "walk 1s", "-o", str(out), "--size", "32x24")
    assert code == 0, output
    assert "50 frames at 50 fps" in output and "the character's 60 is faster" in output
    assert sum(gif_delays_ms(out)) == 1000
