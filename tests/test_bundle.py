"""Character bundle: round trip, integrity, version refusal, graph/model mismatch, info."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.bundle import CHARACTER_VERSION, build_bundle, describe, load_character
from dynsurf.errors import FormatError, InputError
from dynsurf.model.store import load_model
from tests.synth import conftest as synth_fixtures

pytestmark = pytest.mark.slow

# the session fixtures of tests/synth/conftest.py, shared with this top-level test module
sample_model_and_graph = synth_fixtures.sample_model_and_graph
sample_character = synth_fixtures.sample_character


def test_round_trip_animates_without_the_dataset(sample_character, sample_model_and_graph):
    model = load_model(sample_model_and_graph[0])
    ch = load_character(sample_character)
    assert ch.motions == model.motion_names == ["walk", "run", "jump", "dance_a"]
    assert ch.fps == model.fps and ch.up_axis == model.up_axis
    for m in ch.motions:
        assert np.array_equal(ch.latents[m], model.latents[m])
        assert np.array_equal(ch.roots[m], model.roots[m])
    z = ch.latents["run"][:3]
    assert np.allclose(ch.codec.decode(z), model.codec.decode(z), atol=1e-6)
    assert ch.graph.num_nodes == sum(len(model.latents[m]) for m in ch.motions)
    assert np.array_equal(ch.faces, model.faces) and ch.faces.dtype == np.int32
    assert np.load(sample_character / "faces.npy").dtype == np.uint16  # 1,229 vertices
    manifest = json.loads((sample_character / "character.json").read_text())
    assert manifest["format"] == "dynsurf.character"
    assert set(manifest["files"]) >= {"latents.npz", "roots.npz", "faces.npy"}
    assert all(len(f["sha256"]) == 64 for f in manifest["files"].values())


def test_info_breaks_the_size_down(sample_character):
    d = describe(sample_character)
    s = d["sizes"]
    parts = ("decoder_bytes", "latent_bytes", "graph_bytes", "faces_bytes", "root_bytes")
    assert all(s[k] > 0 for k in parts)
    assert s["total_bytes"] == sum(s[k] for k in parts) + s["encoder_bytes"]
    assert s["encoder_bytes"] == 0  # PCA has no encoder weights
    assert s["latent_bytes"] >= d["frames"] * d["latent_dim"] * 4
    from dynsurf.cli import app

    out = CliRunner().invoke(app, ["info", str(sample_character)])
    assert out.exit_code == 0, out.output
    assert "decoder_bytes" in out.output and "kind: character" in out.output


def test_tampered_byte_is_refused_naming_the_file(sample_character, tmp_path):
    bad = tmp_path / "bad.character"
    shutil.copytree(sample_character, bad)
    target = bad / "latents.npz"
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0x01
    target.write_bytes(bytes(data))
    with pytest.raises(FormatError, match=r"latents\.npz.*SHA-256"):
        load_character(bad)
    data[len(data) // 2] ^= 0x01
    target.write_bytes(bytes(data))
    load_character(bad)  # restored: accepted again
    (bad / "roots.npz").unlink()
    with pytest.raises(FormatError, match="missing"):
        load_character(bad)


def test_other_version_is_refused_with_a_clear_message(sample_character, tmp_path):
    newer = tmp_path / "newer.character"
    shutil.copytree(sample_character, newer)
    mpath = newer / "character.json"
    m = json.loads(mpath.read_text())
    m["version"] = CHARACTER_VERSION + 1
    m["written_by"] = "dynsurf 9.0"
    mpath.write_text(json.dumps(m))
    with pytest.raises(FormatError, match=r"version 2 \(written by dynsurf 9.0\).*upgrade"):
        load_character(newer)


def test_graph_from_another_model_is_refused(sample_model_and_graph, low_res_sample,
                                             tmp_path):
    from dynsurf.codec.base import FitConfig
    from dynsurf.model.train import train_model

    _, graph = sample_model_and_graph
    other = train_model(low_res_sample, tmp_path / "other_model", codec_name="pca",
                        config=FitConfig(latent_dim=8, seed=0))
    with pytest.raises(InputError, match="built from another model"):
        build_bundle(other, graph, tmp_path / "x.character")
    assert not (tmp_path / "x.character").exists()


def test_existing_output_needs_overwrite(sample_model_and_graph, sample_character):
    model, graph = sample_model_and_graph
    with pytest.raises(InputError, match="already exists"):
        build_bundle(model, graph, Path(sample_character))


def test_bundle_refuses_a_graph_built_from_another_dataset_with_the_same_names(
        tmp_path: Path) -> None:
    """A graph built from a dataset whose motions are named and sized like the model's but hold
    other frames (here walk and run swapped) was bundled silently: its transitions belong to
    other poses. The model records its training dataset's content hash; bundle compares."""
    import numpy as np

    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.data.dataset import Dataset
    from dynsurf.errors import InputError
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model
    from tests._artifacts import grid_mesh, wave

    base, faces = grid_mesh()
    clips = {"walk": wave(base, 60, 1.0), "run": wave(base, 60, 2.0)}
    for name, order in (("ds", ("walk", "run")), ("other", ("run", "walk"))):
        with Dataset.build(tmp_path / name, faces, len(base), fps=30.0) as ds:
            for seq, clip in zip(("walk", "run"), order, strict=True):
                ds.append_motion(seq, clips[clip], np.zeros((60, 3), np.float32))
    model = train_model(tmp_path / "ds", tmp_path / "model", codec_name="pca",
                        config=FitConfig(latent_dim=4, seed=0))
    own = save_graph(build_graph(open_input(tmp_path / "ds")).graph, tmp_path / "g_own")
    build_bundle(model, own, tmp_path / "ok.character")  # its own dataset's graph is fine
    other = save_graph(build_graph(open_input(tmp_path / "other")).graph, tmp_path / "g")
    with pytest.raises(InputError, match="another dataset"):
        build_bundle(model, other, tmp_path / "c.character")
    assert not (tmp_path / "c.character").exists()


@pytest.mark.parametrize("field, value, message", [
    ("codec", {"name": "nonsense"}, "codec 'nonsense' is not one this dynsurf has"),
    ("num_vertices", 1, "disagrees with character.json"),
    ("latent_dim", 1, "disagrees with character.json"),
])
def test_info_refuses_what_loading_refuses(sample_character, tmp_path, field, value,
                                           message):
    """`info` said "verified" for a bundle that `render` then refused: it runs the loader's
    check now, not a copy of part of it."""
    from dynsurf.cli import app

    bad = tmp_path / "bad.character"
    shutil.copytree(sample_character, bad)
    mpath = bad / "character.json"
    m = json.loads(mpath.read_text())
    m[field] = value if field != "codec" else {**m["codec"], **value}
    mpath.write_text(json.dumps(m))
    with pytest.raises(FormatError, match=message):
        load_character(bad)
    with pytest.raises(FormatError, match=message):
        describe(bad)
    out = CliRunner().invoke(app, ["info", str(bad)])
    assert isinstance(out.exception, FormatError) and "verified" not in out.output, out.output


def _rerecord(bundle: Path, rel: str) -> None:
    """Record `rel`'s new size and SHA-256 in character.json (as a writer that had changed it
    would), so that only the edited value is wrong."""
    import hashlib

    mpath = bundle / "character.json"
    m = json.loads(mpath.read_text())
    data = (bundle / rel).read_bytes()
    m["files"][rel].update(sha256=hashlib.sha256(data).hexdigest(), bytes=len(data))
    mpath.write_text(json.dumps(m))


def test_a_bundle_has_one_capture_rate(sample_character, tmp_path):
    """character.json `fps`, its `graph.fps` and graph/graph.json `fps` were three copies
    never compared: a bundle whose copies disagree loaded and played at whichever one a
    reader took. Now it is one FormatError; a bundle without the `graph.fps` copy loads."""
    fps = load_character(sample_character).fps
    copy = tmp_path / "copy.character"
    shutil.copytree(sample_character, copy)
    mpath = copy / "character.json"
    m = json.loads(mpath.read_text())
    assert m["fps"] == m["graph"]["fps"] == fps
    m["graph"]["fps"] = fps + 5
    mpath.write_text(json.dumps(m))
    with pytest.raises(FormatError, match=r"character\.json graph\.fps.*one capture rate"):
        load_character(copy)
    del m["graph"]  # as a bundle written before the copy: the rate is character.json's
    mpath.write_text(json.dumps(m))
    assert load_character(copy).fps == fps
    gpath = copy / "graph" / "graph.json"
    g = json.loads(gpath.read_text())
    g["fps"] = fps * 2
    gpath.write_text(json.dumps(g))
    _rerecord(copy, "graph/graph.json")
    with pytest.raises(FormatError, match=r"graph/graph\.json.*one capture rate"):
        load_character(copy)
