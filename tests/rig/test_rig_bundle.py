"""The rig inside the character bundle: `dynsurf bundle MODEL GRAPH --rig RIG` ships it,
`load_character` loads it (verified like the rest), `Character.pose_surface` poses it, a rig
of another model is refused, old bundles load unchanged; `dynsurf rig` end to end."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.bundle import build_bundle, describe, load_character
from dynsurf.cli import app
from dynsurf.errors import FormatError, InputError, InvalidValueError, TopologyMismatchError
from dynsurf.rig.rig import Rig
from dynsurf.rig.skeleton import Poses
from dynsurf.rig.store import _sha256, save_rig
from tests._artifacts import Artifacts, build_artifacts
from tests.rig._chain import model_rig
from tests.test_untrusted_artifacts import run_cli

pytestmark = pytest.mark.slow

runner = CliRunner()


@pytest.fixture(scope="module")
def art(tmp_path_factory: pytest.TempPathFactory) -> Artifacts:
    return build_artifacts(tmp_path_factory.mktemp("rigbundle"))


@pytest.fixture(scope="module")
def rig_dir(art: Artifacts, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_rig(model_rig(art.model), tmp_path_factory.mktemp("rig") / "r.rig")


@pytest.fixture(scope="module")
def rigged(art: Artifacts, rig_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("char") / "c.character"
    r = runner.invoke(app, ["bundle", str(art.model), str(art.graph), "--rig", str(rig_dir),
                            "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "rig" in r.stdout
    return out


def test_the_bundle_carries_the_rig(rigged: Path, rig_dir: Path) -> None:
    from dynsurf.rig.store import load_rig

    ch = load_character(rigged)
    assert isinstance(ch.rig, Rig) and ch.rig.skeleton.names == ("root", "tip")
    want = load_rig(rig_dir)
    p = want.motions["walk"]
    out = ch.pose_surface(p.rotations, p.root)
    assert out.shape == (60, 36, 3)
    np.testing.assert_allclose(out, want.pose_surface(p), atol=1e-6)
    d = describe(rigged)
    assert d["rig"]["joints"] == 2 and d["sizes"]["rig_bytes"] > 0
    # the surface posed from the captured poses is the captured (decoded) surface
    frames = ch.codec.decode(ch.latents["walk"]) + ch.roots["walk"][:, None]
    assert np.abs(out - frames).mean() < 0.5 * np.abs(ch.rig.skinning(p) - frames).mean()


def test_old_bundles_load_without_a_rig(art: Artifacts) -> None:
    ch = load_character(art.character)
    assert ch.rig is None
    q = np.zeros((1, 2, 4))
    q[..., 3] = 1
    with pytest.raises(InputError, match="has no rig"):
        ch.pose_surface(q, np.zeros((1, 3)))


def test_pose_surface_refuses_the_wrong_skeleton(rigged: Path) -> None:
    ch = load_character(rigged)
    q = np.zeros((2, 5, 4))
    q[..., 3] = 1
    with pytest.raises(InvalidValueError, match="5 joints"):
        ch.pose_surface(q, np.zeros((2, 3)))


def test_a_rig_of_another_model_is_refused(art: Artifacts, tmp_path: Path) -> None:
    rig = model_rig(art.model, corrective=False)
    short = Rig(rig.skeleton, rig.skin, rig.rest_vertices,
                {"walk": rig.motions["walk"], "run": rig.motions["run"].slice(0, 10)},
                None, dict(rig.meta))
    bad = save_rig(short, tmp_path / "short.rig")
    with pytest.raises(InputError, match="motions"):
        build_bundle(art.model, art.graph, tmp_path / "x", rig=bad)
    other = save_rig(Rig(rig.skeleton, rig.skin, rig.rest_vertices, rig.motions, None,
                         dict(rig.meta, topology_hash="0123abcd")), tmp_path / "other.rig")
    with pytest.raises(TopologyMismatchError):
        build_bundle(art.model, art.graph, tmp_path / "y", rig=other)
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_a_tampered_bundled_rig_is_refused(rigged: Path, tmp_path: Path) -> None:
    c = shutil.copytree(rigged, tmp_path / "c")
    f = c / "rig" / "rest.npy"
    b = bytearray(f.read_bytes())
    b[-2] ^= 1
    f.write_bytes(bytes(b))
    with pytest.raises(FormatError, match=r"rig/rest\.npy: SHA-256"):
        load_character(c)
    # consistent hashes, but the rig disagrees with the bundle
    c2 = shutil.copytree(rigged, tmp_path / "c2")
    m = json.loads((c2 / "rig" / "rig.json").read_text())
    m["topology_hash"] = "deadbeef"
    (c2 / "rig" / "rig.json").write_text(json.dumps(m))
    cm = json.loads((c2 / "character.json").read_text())
    f = c2 / "rig" / "rig.json"
    cm["files"]["rig/rig.json"] = {"sha256": _sha256(f), "bytes": f.stat().st_size,
                                   "role": "rig"}
    (c2 / "character.json").write_text(json.dumps(cm))
    with pytest.raises(FormatError, match="disagree"):
        load_character(c2)


def test_rig_verb_errors(art: Artifacts, tmp_path: Path,
                         capsys: pytest.CaptureFixture[str]) -> None:
    code, out = run_cli(capsys, "rig", art.graph, "-o", tmp_path / "r")
    assert code == 2 and "not a dynsurf model" in out and "Traceback" not in out
    code, out = run_cli(capsys, "rig", art.model, "-o", tmp_path / "r", "--components", 65)
    assert code == 2 and "--components" in out
    (tmp_path / "m.json").write_text("[]")
    code, out = run_cli(capsys, "rig", art.model, "-o", tmp_path / "r", "--map",
                        tmp_path / "m.json")
    assert code == 2 and "m.json" in out and "JSON object" in out
    assert not (tmp_path / "r").exists()


@pytest.mark.skipif(importlib.util.find_spec("dynsurf.rig.fit") is None,
                    reason="the skeleton fitter (dynsurf.rig.fit, branch rigfit) is not merged")
def test_rig_verb_end_to_end(art: Artifacts, tmp_path: Path) -> None:
    out = tmp_path / "fitted.rig"
    r = runner.invoke(app, ["rig", str(art.model), "-o", str(out), "--joints", "3"])
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith(f"wrote {out}: ")
    from dynsurf.rig.store import load_rig

    rig = load_rig(out)
    assert rig.skeleton.num_joints <= 3 and list(rig.motions) == ["walk", "run"]
    p = Poses(rig.motions["run"].rotations, rig.motions["run"].root)
    assert rig.pose_surface(p).shape == (60, 36, 3)
    c = build_bundle(art.model, art.graph, tmp_path / "c", rig=out)
    assert load_character(c).rig is not None
