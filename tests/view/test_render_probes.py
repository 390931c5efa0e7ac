"""Hostile `render --path` inputs on a tiny synthetic character whose first motion stands still
and whose second travels (no real capture needed; built in about a second)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.errors import InputError
from tests._artifacts import grid_mesh, wave


@pytest.fixture(scope="module")
def idle_walk(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Character with motions `idle` (root still) and `walk` (root moves 1 unit/s along x)."""
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.dataset import Dataset
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    root = tmp_path_factory.mktemp("idle_walk")
    base, faces = grid_mesh()
    with Dataset.build(root / "ds", faces, len(base), fps=30.0) as ds:
        for name, freq, speed in (("idle", 1.0, 0.0), ("walk", 2.0, 1.0)):
            r = np.zeros((60, 3), np.float32)
            r[:, 0] = np.arange(60) * speed / 30.0
            ds.append_motion(name, wave(base, 60, freq), r)
    model = train_model(root / "ds", root / "model", codec_name="pca",
                        config=FitConfig(latent_dim=4, seed=0))
    graph = save_graph(build_graph(open_input(model)).graph, root / "graph")
    return Path(build_bundle(model, graph, root / "c.character"))


def render(character: Path, *args: str) -> tuple[int, str, BaseException | None]:
    res = CliRunner().invoke(app, ["render", str(character), *args])
    return res.exit_code, res.output, res.exception


@pytest.mark.slow
def test_path_defaults_to_the_first_travelling_motion(idle_walk, tmp_path):
    # --help: "--motion ... (default: the script's first, else the first travelling)"
    code, out, exc = render(idle_walk, "--path", "0,0; 2,0", "-o", str(tmp_path / "p.gif"),
                            "--size", "32x32", "--quiet")
    assert code == 0, (out, exc)
    assert (tmp_path / "p.gif").is_file()


@pytest.mark.parametrize(("path", "message"), [
    ("0,0; 1e300,0", "too large"),  # was an OverflowError traceback
    ("0,0; 1e6,0", "more than the 600 s one render makes"),
])
def test_a_path_too_long_for_one_render_is_refused_before_any_work(idle_walk, tmp_path, path,
                                                                   message):
    code, out, exc = render(idle_walk, "--path", path, "--motion", "walk",
                            "-o", str(tmp_path / "p.mp4"))
    assert code != 0 and isinstance(exc, InputError), (out, exc)
    assert message in str(exc)
    assert not (tmp_path / "p.mp4").exists()


def test_script_with_path_is_refused_not_half_ignored(idle_walk, tmp_path):
    code, out, exc = render(idle_walk, "--path", "0,0; 2,0", "--script", "walk 1s, idle 5s",
                            "-o", str(tmp_path / "p.gif"))
    assert code != 0 and isinstance(exc, InputError), (out, exc)
    assert "--script" in str(exc) and "--path" in str(exc)
    assert not (tmp_path / "p.gif").exists()


def test_output_and_export_naming_one_path_are_refused_before_any_work(idle_walk, tmp_path):
    # a folder name is both a PNG-frames output and an OBJ export: the export was written,
    # then the frames refused to replace it (exit 2 with half the work on disk)
    target = tmp_path / "same_obj"
    code, out, exc = render(idle_walk, "--script", "walk 0.3s", "--export", str(target),
                            "-o", str(tmp_path / "." / "same_obj"), "--size", "32x32")
    assert code != 0 and isinstance(exc, InputError), (out, exc)
    assert "same path" in str(exc)
    assert not target.exists()


@pytest.mark.slow
@pytest.mark.parametrize(("args", "size"), [
    (["--size", "640x480"], (640, 480)),  # was silently 1400x420: taken for the default
    (["--size", "320x96"], (320, 96)),
    ([], (1400, 420)),  # a strip's own default
])
def test_an_interpolation_strip_has_the_size_asked_for(idle_walk, tmp_path, args, size):
    from PIL import Image

    out = tmp_path / "strip.png"
    code, text, exc = render(idle_walk, "--interpolate", "idle:walk", "--steps", "3",
                             "-o", str(out), *args)
    assert code == 0, (text, exc)
    with Image.open(out) as im:
        assert im.size == size
    assert f"{size[0]}x{size[1]}" in text


@pytest.mark.parametrize("name", [".mp4", ".GIF", ".png"])
def test_a_bare_suffix_output_name_is_refused_not_made_a_hidden_frames_folder(idle_walk,
                                                                             tmp_path, name):
    code, out, exc = render(idle_walk, "--script", "walk 0.3s", "-o", str(tmp_path / name),
                            "--size", "32x32")
    assert code != 0 and isinstance(exc, InputError), (out, exc)
    assert "name" in str(exc)
    assert not (tmp_path / name).exists()


def test_motion_without_path_is_refused_not_ignored(idle_walk, tmp_path):
    # --script "idle 1s" --motion walk rendered idle and said nothing of --motion
    code, out, exc = render(idle_walk, "--script", "idle 1s", "--motion", "walk",
                            "-o", str(tmp_path / "x.gif"), "--size", "32x32")
    assert code != 0 and isinstance(exc, InputError), (out, exc)
    assert "--motion needs --path" in str(exc)
    assert not (tmp_path / "x.gif").exists()


def test_steps_without_interpolate_is_refused_not_ignored(idle_walk, tmp_path):
    code, out, exc = render(idle_walk, "--script", "idle 0.3s", "--steps", "30",
                            "-o", str(tmp_path / "x.gif"), "--size", "32x32")
    assert code != 0 and isinstance(exc, InputError), (out, exc)
    assert "--steps needs --interpolate" in str(exc)
    assert not (tmp_path / "x.gif").exists()
