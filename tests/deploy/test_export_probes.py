"""Regressions from probing `dynsurf export CHARACTER` and `dynsurf web` with hostile inputs
(file names that need URI escaping, ...)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest

from dynsurf.bundle import load_character
from dynsurf.deploy.glb import export_gltf
from dynsurf.errors import OutputError
from tests.deploy.test_glb import _validate, assert_every_keyframe_exact

pytestmark = pytest.mark.slow


def test_gltf_buffer_uri_is_escaped_for_a_name_with_spaces_hash_and_percent(
        pca_character: Path, tmp_path: Path) -> None:
    char = load_character(pca_character)
    out = tmp_path / "my char#1 100%.gltf"
    res = export_gltf(char, out)
    bin_path = res.paths[1]
    assert res.paths[0] == out and bin_path.parent == tmp_path and bin_path.is_file()
    assert bin_path.name.startswith("my char#1 100%.gltf.") and bin_path.suffix == ".bin"
    uri = json.loads(out.read_text())["buffers"][0]["uri"]
    # a relative URI reference (RFC 3986): '#' would start a fragment, '%' an escape
    assert " " not in uri and "#" not in uri and unquote(uri) == bin_path.name
    report = _validate(out)
    bad = [m for m in report["issues"]["messages"] if m["severity"] <= 1]
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, bad
    assert_every_keyframe_exact(char, out)


@pytest.mark.parametrize("name", ["plain.gltf"])
def test_plain_gltf_buffer_uri_is_the_bare_name(pca_character: Path, tmp_path: Path,
                                                name: str) -> None:
    res = export_gltf(load_character(pca_character), tmp_path / name)
    uri = json.loads((tmp_path / name).read_text())["buffers"][0]["uri"]
    assert uri == res.paths[1].name and re.fullmatch(r"plain\.gltf\.[0-9a-f]{16}\.bin", uri)


# ---------------------------------------------------------------------------- 65,536 vertices
def _grid_character(root: Path, n: int) -> Path:
    """A PCA character of an n x n rippling grid (n * n vertices), built as the CLI does."""
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.dataset import Dataset
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model
    from tests._artifacts import grid_mesh, wave

    base, faces = grid_mesh(n)
    base *= 6.0 / n  # a grid about 0.6 wide, whatever n
    with Dataset.build(root / "ds", faces, len(base), fps=30.0) as ds:
        for name, freq in (("walk", 1.0), ("run", 2.0)):
            ds.append_motion(name, wave(base, 30, freq), np.zeros((30, 3), np.float32))
    model = train_model(root / "ds", root / "model", codec_name="pca",
                        config=FitConfig(latent_dim=3, seed=0))
    graph = save_graph(build_graph(open_input(model)).graph, root / "graph")
    return Path(build_bundle(model, graph, root / "grid.character"))


@pytest.fixture(scope="module")
def grid_65536(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _grid_character(tmp_path_factory.mktemp("grid65536"), 256)


def test_web_faces_of_65536_vertices_are_uint32(grid_65536: Path, tmp_path: Path) -> None:
    """WebGL 2 always restarts primitives at index 0xFFFF of a uint16 index buffer, so the
    vertex 65,535 cannot be addressed with uint16 indices: 65,536 vertices need uint32."""
    from dynsurf.deploy.web_assets import write_web_character

    char = load_character(grid_65536)
    assert char.num_vertices == 65536 and int(char.faces.max()) == 65535
    write_web_character(char, tmp_path / "character")
    manifest = json.loads((tmp_path / "character" / "character.json").read_text())
    faces = manifest["arrays"]["faces"]
    assert faces["dtype"] == "uint32" and faces["bytes"] == 4 * 3 * len(char.faces)


def test_glb_of_65536_vertices_has_uint32_indices_and_is_valid(grid_65536: Path,
                                                                tmp_path: Path) -> None:
    char = load_character(grid_65536)
    out = tmp_path / "grid.glb"
    export_gltf(char, out)
    from tests.deploy.gltf_reference import Gltf

    g = Gltf(out).g
    assert g.accessors[g.meshes[0].primitives[0].indices].componentType == 5125
    report = _validate(out)
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0
    assert_every_keyframe_exact(char, out)


def test_web_takes_quiet_like_the_other_writing_verbs(pca_character: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from dynsurf.cli import app

    runner = CliRunner()
    r = runner.invoke(app, ["web", str(pca_character), "-o", str(tmp_path / "site"), "-q"])
    assert r.exit_code == 0, r.output
    assert r.output == "" and (tmp_path / "site" / "index.html").is_file()
    r = runner.invoke(app, ["web", str(pca_character), "-o", str(tmp_path / "site2")])
    assert r.exit_code == 0 and "wrote" in r.output and "http.server" in r.output


@pytest.mark.parametrize("args", [["-o", "x.glb"], ["-o", "x.gltf"],
                                  ["-o", "x", "--format", "glb"]])
def test_gltf_export_of_a_non_character_says_it_needs_a_character(
        dynsurf_character: Path, tmp_path: Path, args: list[str]) -> None:
    """A model, a dataset or a missing path exported to glTF: refused as "not a character",
    not with the dataset path's "--format is required" / "not a dynsurf dataset"."""
    import os
    import subprocess
    import sys

    from tests.deploy.test_glb import REPO

    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    model = dynsurf_character.parent / "model"
    for source in (model, tmp_path / "missing"):
        r = subprocess.run([sys.executable, "-m", "dynsurf.cli", "export", str(source),
                            *[str(tmp_path / a) if a.startswith("x") else a for a in args]],
                           capture_output=True, text=True, env=env, timeout=120)
        assert r.returncode == 2, r.stderr
        assert "not a dynsurf character" in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert not list(tmp_path.glob("x*"))


@pytest.mark.parametrize("verb", ["web", "export"])
def test_output_inside_the_character_bundle_is_refused_and_the_bundle_still_loads(
        pca_character: Path, tmp_path: Path, verb: str) -> None:
    """Writing the site / GLB into the bundle left a file its manifest does not list, and the
    character refused to load from then on."""
    import shutil

    from typer.testing import CliRunner

    from dynsurf.cli import app

    bundle = shutil.copytree(pca_character, tmp_path / "c.character")
    before = sorted(p.relative_to(bundle) for p in bundle.rglob("*"))
    target = bundle / ("site" if verb == "web" else "c.glb")
    for out in (target, bundle) if verb == "web" else (target,):  # export: a dir is refused
        r = CliRunner().invoke(app, [verb, str(bundle), "-o", str(out), "--overwrite"])
        assert isinstance(r.exception, OutputError), (r.exit_code, r.output, r.exception)
        assert "inside the character bundle" in str(r.exception)
    assert sorted(p.relative_to(bundle) for p in bundle.rglob("*")) == before
    load_character(bundle)
