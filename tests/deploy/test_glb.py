"""`dynsurf export CHARACTER -o x.glb`: every keyframe of every clip, rebuilt from the file by
code that is not the exporter (pygltflib + the maths in gltf_reference.py), equals
`codec.decode(latents) + root` in glTF space (+Y up, metres) within 1e-5 of the diagonal; the
Khronos validator, trimesh and Blender accept it (three.js: test_glb_threejs.py)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.bundle import Character, load_character
from dynsurf.cli import app
from dynsurf.deploy.glb import export_gltf
from dynsurf.errors import DynsurfError
from tests.deploy.gltf_reference import Gltf

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
VALIDATOR_DIR = REPO / ".tools" / "node"
TOL = 1e-5  # of the bounding-box diagonal

#: data up axis -> glTF +Y (written out here, independently of the exporter)
TO_Y_UP = {"y": np.eye(3), "z": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
           "x": np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])}
METRES = {"m": 1.0, "mm": 0.001, "cm": 0.01}


def expected_frames(char: Character, motion: str) -> np.ndarray:
    """codec.decode(latents) + root, in glTF coordinates: (T, N, 3)."""
    world = char.codec.decode(char.latents[motion]).astype(np.float64)
    world = world + char.roots[motion].astype(np.float64)[:, None, :]
    return METRES.get(char.units, 1.0) * world @ TO_Y_UP[char.up_axis].T


def diagonal(v: np.ndarray) -> float:
    p = v.reshape(-1, 3)
    return float(np.linalg.norm(p.max(0) - p.min(0)))


def assert_every_keyframe_exact(char: Character, path: Path, tol: float = TOL) -> float:
    g = Gltf(path)
    names = [a.name for a in g.g.animations]
    assert names == char.motions
    worst = 0.0
    for ai, m in enumerate(char.motions):
        exp = expected_frames(char, m)
        diag = diagonal(exp)
        for k in range(len(exp)):
            err = float(np.abs(g.vertices(ai, k) - exp[k]).max()) / diag
            assert err < tol, f"{path.name}: clip {m!r} keyframe {k}: error {err:.2e} of diagonal"
            worst = max(worst, err)
    return worst


@pytest.fixture(scope="module")
def exports(dynsurf_character: Path, pca_character: Path,
            tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Character, Path]]:
    """label -> (character, written file), one per representation the tests check."""
    out = tmp_path_factory.mktemp("glb")
    dyn, pca = load_character(dynsurf_character), load_character(pca_character)
    plan = {
        "skin": (dyn, "skin.glb", {}),
        "dynsurf-morph": (dyn, "dynsurf-morph.glb", {"representation": "morph"}),
        "pca": (pca, "pca.glb", {}),
        "pca-gltf": (pca, "pca.gltf", {}),
        "skin-gltf": (dyn, "skin.gltf", {}),
        "pca-int16": (pca, "pca-int16.glb", {"representation": "morph", "targets": "int16"}),
    }
    got = {}
    for label, (char, name, kw) in plan.items():
        export_gltf(char, out / name, **kw)  # type: ignore[arg-type]
        got[label] = (char, out / name)
    return got


@pytest.mark.parametrize("label", ["skin", "dynsurf-morph", "pca", "pca-gltf", "skin-gltf"])
def test_every_keyframe_matches_the_decode(exports: dict, label: str) -> None:
    char, path = exports[label]
    assert_every_keyframe_exact(char, path)


def test_representations_follow_the_codec(exports: dict) -> None:
    skin = Gltf(exports["skin"][1]).g
    assert skin.skins and skin.nodes[skin.scenes[0].nodes[-1]].skin == 0
    # the skinned mesh node sits at the scene root with no transform (glTF ignores it)
    mesh_node = skin.nodes[skin.scenes[0].nodes[-1]]
    assert mesh_node.translation is None and mesh_node.rotation is None
    for name in ("pca", "dynsurf-morph"):
        g = Gltf(exports[name][1])
        assert not g.g.skins
        (prim,) = g.g.meshes[0].primitives
        assert len(prim.targets) == exports[name][0].latent_dim
        # weights stay inside [-1, 1] (engines clamp there), and reach it
        w = np.concatenate([g.accessor(s.output)[:, 0] for a in g.g.animations
                            for s in a.samplers if g.accessor(s.output).shape[1] == 1])
        assert np.abs(w).max() <= 1.0 + 1e-6 and np.abs(w).max() > 0.999


def test_quantised_targets_are_smaller_and_close(exports: dict) -> None:
    char, path = exports["pca-int16"]
    assert path.stat().st_size < 0.8 * exports["pca"][1].stat().st_size
    g = Gltf(path)
    assert "KHR_mesh_quantization" in (g.g.extensionsRequired or [])
    # not exact, but close: int16 with one scale for all targets
    for ai, m in enumerate(char.motions):
        exp = expected_frames(char, m)
        k = len(exp) // 2
        assert float(np.abs(g.vertices(ai, k) - exp[k]).max()) / diagonal(exp) < 1e-4


def test_motion_graph_travels_in_the_file(exports: dict) -> None:
    char, path = exports["skin"]
    g = Gltf(path)
    ext = g.g.extensions["DYNSURF_motion_graph"]
    assert "DYNSURF_motion_graph" in g.g.extensionsUsed
    assert [m["name"] for m in ext["motions"]] == char.motions
    assert ext["fps"] == char.fps and ext["up_axis"] == char.up_axis
    offsets = char.frame_offsets()
    for i, m in enumerate(ext["motions"]):
        assert m["offset"] == offsets[m["name"]] and m["animation"] == i
        assert m["frames"] == char.frames(m["name"])
    E = char.graph.edges
    for field in ("src", "dst", "kind", "c_l", "b_u", "b_v", "warp_offsets", "warp_u",
                  "warp_v"):
        np.testing.assert_array_equal(g.extension_array(f"edge_{field}"), getattr(E, field))
    np.testing.assert_array_equal(g.extension_array("edge_cost"), E.cost)
    np.testing.assert_array_equal(g.extension_array("next_edge"), char.graph.next_edge_table)
    np.testing.assert_array_equal(g.extension_array("default_next"), char.graph.default_next)
    np.testing.assert_array_equal(g.extension_array("dist_to_motion"), char.graph.dist_to_motion)
    np.testing.assert_array_equal(g.extension_array("latents"), char.all_latents())
    np.testing.assert_array_equal(g.extension_array("roots"), char.all_roots())
    # the skin's decoder parameters: bones(z) = x0 + z . basis rebuilds the bones exactly
    from dynsurf.codec.structure import decoder_structure

    s = decoder_structure(char.codec)
    np.testing.assert_array_equal(g.extension_array("bones_x0"), s.x0)
    np.testing.assert_array_equal(g.extension_array("bones_basis").astype(np.float32), s.basis)


def test_trimesh_loads_it(exports: dict) -> None:
    import trimesh

    for label in ("skin", "pca"):
        char, path = exports[label]
        scene = trimesh.load(path, force="scene")
        (mesh,) = scene.geometry.values()
        assert len(mesh.vertices) == char.num_vertices
        assert len(mesh.faces) == len(char.faces)


# ---------------------------------------------------------------------------- the validator
def _validate(path: Path) -> dict:
    if not (VALIDATOR_DIR / "node_modules" / "gltf-validator").is_dir() or not shutil.which(
            "node"):
        pytest.skip(f"Khronos gltf-validator not installed in {VALIDATOR_DIR} "
                    "(scripts/test.sh installs it with npm)")
    r = subprocess.run(["node", str(Path(__file__).with_name("validate_gltf.cjs")),
                        str(VALIDATOR_DIR), str(path)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.mark.parametrize("label", ["skin", "pca", "dynsurf-morph", "pca-int16", "pca-gltf",
                                   "skin-gltf"])
def test_khronos_validator_reports_no_errors_or_warnings(exports: dict, label: str) -> None:
    report = _validate(exports[label][1])
    issues = report["issues"]
    bad = [m for m in issues["messages"] if m["severity"] <= 1]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, bad
    assert issues["numHints"] == 0
    # the only infos: our extension is unknown to the validator, and its data view is
    # referenced by that extension only (docs/formats.md lists them)
    assert {m["code"] for m in issues["messages"]} <= {"UNSUPPORTED_EXTENSION", "UNUSED_OBJECT"}
    info = report["info"]
    assert info["animationCount"] == len(exports[label][0].motions)


# ---------------------------------------------------------------------------- Blender
def test_blender_imports_it_and_matches_the_decode(exports: dict, tmp_path: Path) -> None:
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("Debian's blender is not installed (scripts/test.sh installs it)")
    numpy_site = os.path.dirname(os.path.dirname(np.__file__))
    to_blender = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # glTF (x, y, z) -> (x, -z, y)
    for label in ("skin", "pca"):
        char, path = exports[label]
        requests = [f"{m}:{k}" for m in char.motions for k in (0, char.frames(m) // 2)]
        out = tmp_path / f"{label}.npz"
        r = subprocess.run([blender, "-b", "--factory-startup", "--python",
                            str(Path(__file__).with_name("blender_eval.py")), "--", str(path),
                            numpy_site, str(out), repr(char.fps), *requests],
                           capture_output=True, text=True, timeout=300)
        assert "BLENDER_EVAL_OK" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
        with np.load(out) as got:
            for req in requests:
                m, k = req.rsplit(":", 1)
                exp = expected_frames(char, m)
                want = exp[int(k)] @ to_blender.T
                err = float(np.abs(got[req] - want).max()) / diagonal(exp)
                assert err < TOL, f"Blender, {label} {req}: error {err:.2e} of diagonal"


# ---------------------------------------------------------------------------- the command
def test_cli_exports_a_character_and_still_exports_datasets(
        dynsurf_character: Path, pca_character: Path, low_res_sample: Path,
        tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "c.glb"
    r = runner.invoke(app, ["export", str(dynsurf_character), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "skin" in r.output and out.stat().st_size > 0
    assert_every_keyframe_exact(load_character(dynsurf_character), out)
    # the format follows the suffix; --format overrides it
    for name in ("d.json", "e.bin"):  # .gltf JSON under another name; its buffer beside it
        r = runner.invoke(app, ["export", str(dynsurf_character), "-o", str(tmp_path / name),
                                "--format", "gltf"])
        assert r.exit_code == 0, r.output
        doc = json.loads((tmp_path / name).read_text())
        assert doc["asset"]["version"] == "2.0" and doc["buffers"][0]["uri"] != name
        assert_every_keyframe_exact(load_character(dynsurf_character), tmp_path / name)

    # refusals: a DynsurfError (the CLI prints it as one line, exit 2), nothing written
    def refused(args: list[str], message: str) -> None:
        r = runner.invoke(app, ["export", *args])
        assert isinstance(r.exception, DynsurfError), r.output
        assert message in str(r.exception)

    refused([str(dynsurf_character), "-o", str(out)], "already exists")
    refused([str(dynsurf_character), "-o", str(tmp_path / "c.fbx")], "glTF only")
    refused([str(dynsurf_character), "-o", str(tmp_path / "q.glb"), "--targets", "int8"],
            "morph targets only")
    refused([str(pca_character), "-o", str(tmp_path / "p.glb"), "--representation", "skin"],
            "is not a skin")
    refused([str(low_res_sample), "-o", str(tmp_path / "t.npz")], "--format is required")
    assert not any((tmp_path / n).exists() for n in ("c.fbx", "q.glb", "p.glb"))
    # datasets export as before
    r = runner.invoke(app, ["export", str(low_res_sample), "-o", str(tmp_path / "s.npz"),
                            "--format", "npz", "--sequence", "walk"])
    assert r.exit_code == 0, r.output


def test_dense_codec_character_is_refused_naming_exportable_codecs(
        low_res_sample: Path, tmp_path: Path) -> None:
    from dynsurf.bundle import build_bundle
    from dynsurf.codec.base import FitConfig
    from dynsurf.graph.build import build_graph, open_input
    from dynsurf.graph.store import save_graph
    from dynsurf.model.train import train_model

    cfg = FitConfig(latent_dim=4, epochs=1, device="cpu",
                    options={"optimizer": "adam", "hidden": "16,8"})
    model = train_model(low_res_sample, tmp_path / "m", codec_name="ae", config=cfg)
    graph = save_graph(build_graph(open_input(model)).graph, tmp_path / "g")
    char = build_bundle(model, graph, tmp_path / "ae.character")
    # through the real entry point: one line on stderr, exit 2, no traceback
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "src"),
                                                        os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-m", "dynsurf.cli", "export", str(char), "-o",
                        str(tmp_path / "ae.glb")], capture_output=True, text=True, env=env,
                       timeout=120)
    assert r.returncode == 2, r.stderr
    assert "exportable codecs: dynsurf, pca" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "ae.glb").exists()
