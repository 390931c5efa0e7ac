"""`dynsurf export CHAR -o x.glb --rig`: the rigged glTF, evaluated by code that is not the
exporter. Every keyframe rebuilt from the file (pygltflib + gltf_reference.py's skinning and
morph targets) equals `Rig.pose_surface` of that captured frame in glTF space (1e-5 of the
diagonal with float32 rotations, 1e-4 with the default int16 ones); the Khronos validator
reports nothing; Blender imports one armature with the real hierarchy, artist-readable names
and the material, and plays it to the same surface; three.js in Chromium skins it to the same
surface and `SkeletonUtils.retargetClip` puts another humanoid's clip on it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynsurf.cli import app
from dynsurf.deploy.glb_rig import export_character_rig, export_rigged_gltf
from dynsurf.errors import DynsurfError
from dynsurf.rig.rig import Rig
from dynsurf.rig.skeleton import Poses, Skeleton, forward_kinematics
from tests.deploy.glb_rig_helpers import (
    DEEPMIMIC_LABELS,
    FPS,
    MIXAMO,
    deepmimic_poses,
    deepmimic_rig,
    distance_skin,
)
from tests.deploy.gltf_reference import Gltf
from tests.deploy.test_glb import TO_Y_UP, _validate, diagonal

pytestmark = pytest.mark.slow

TOL_FLOAT = 1e-5  # of the bounding-box diagonal, float32 rotations
TOL_INT16 = 1e-4  # int16 rotations (normalised, 1/32767 per component)
TO_BLENDER = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # glTF (x, y, z) -> (x, -z, y)
CLIPS = {"walk": 24, "run": 12}


def expected(rig: Rig, motion: str, up: str = "y", metres: float = 1.0) -> np.ndarray:
    """`rig.pose_surface` of every captured frame, in glTF space: (T, N, 3) float64."""
    return metres * rig.pose_surface(rig.motions[motion]).astype(np.float64) @ TO_Y_UP[up].T


@pytest.fixture(scope="module")
def rigged(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Rig, np.ndarray, Path]]:
    """label -> (rig, faces, file): the labelled DeepMimic rig with a corrective (int16 and
    float32 rotations, .gltf too), a z-up centimetre one, and an unlabelled one of other
    proportions with no corrective (the retargeting source)."""
    out = tmp_path_factory.mktemp("glb-rig")
    rig, faces = deepmimic_rig(CLIPS)
    zrig, zfaces = deepmimic_rig({"walk": 8}, meta={"up_axis": "z", "units": "cm"})
    src, sfaces = deepmimic_rig({"walk": None}, labelled=False, scale=1.25, corrective=False)
    plan = {
        "rig": (rig, faces, "hero.character", "hero.glb", {}),
        "rig-float": (rig, faces, "hero", "hero-float.glb", {"rotations": "float32"}),
        "rig-gltf": (rig, faces, "hero", "hero.gltf", {}),
        "rig-int16": (rig, faces, "hero", "hero-int16.glb", {"targets": "int16"}),
        "rig-int8": (rig, faces, "hero", "hero-int8.glb", {"targets": "int8"}),
        "z-cm": (zrig, zfaces, "zed", "zed.glb", {}),
        "source": (src, sfaces, "other", "other.glb", {}),
    }
    got = {}
    for label, (r, f, name, file, kw) in plan.items():
        export_rigged_gltf(r, f, out / file, name=name, **kw)  # type: ignore[arg-type]
        got[label] = (r, f, out / file)
    return got


@pytest.mark.parametrize("label, tol", [("rig", TOL_INT16), ("rig-float", TOL_FLOAT),
                                        ("rig-gltf", TOL_INT16), ("z-cm", TOL_INT16),
                                        ("rig-int16", TOL_INT16), ("rig-int8", 5e-4),
                                        ("source", TOL_INT16)])
def test_every_keyframe_is_the_pose_surface(rigged: dict, label: str, tol: float) -> None:
    rig, _, path = rigged[label]
    up, metres = rig.meta["up_axis"], {"m": 1.0, "cm": 0.01}[rig.meta["units"]]
    g = Gltf(path)
    assert [a.name for a in g.g.animations] == list(rig.motions)
    for ai, m in enumerate(rig.motions):
        exp = expected(rig, m, up, metres)
        diag = diagonal(exp)
        for k in range(len(exp)):
            err = float(np.abs(g.vertices(ai, k) - exp[k]).max()) / diag
            assert err < tol, f"{path.name}: {m!r} keyframe {k}: {err:.2e} of the diagonal"
    # and the corrective matters: the skinning alone is far from the file's surface
    if rig.corrective is not None:
        skin_only = metres * rig.skinning(rig.motions[list(rig.motions)[0]]) @ TO_Y_UP[up].T
        assert np.abs(g.vertices(0, 0) - skin_only[0]).max() / diagonal(skin_only) > 1e-3


def test_one_node_per_joint_with_the_real_hierarchy(rigged: dict) -> None:
    rig, _, path = rigged["rig"]
    g = Gltf(path).g
    sk = rig.skeleton
    (skin,) = g.skins
    joints = skin.joints
    assert len(joints) == sk.num_joints
    names = [g.nodes[j].name for j in joints]
    # humanoid labels become Mixamo names
    assert names == [MIXAMO[DEEPMIMIC_LABELS[n]] for n in sk.names]
    parent_of = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}
    for j, node in enumerate(joints):
        want = sk.parents[j]
        if want < 0:  # the root joint hangs from the armature node, "<name> rig"
            assert g.nodes[parent_of[node]].name == "hero rig"
            assert skin.skeleton == node
        else:
            assert parent_of[node] == joints[want]
        np.testing.assert_allclose(g.nodes[node].translation or [0, 0, 0], sk.offsets[j],
                                   atol=1e-12)
    # the skinned mesh sits at the scene root with no transform; its material is PBR
    mesh_node = [n for n in g.nodes if n.mesh is not None]
    assert len(mesh_node) == 1 and mesh_node[0].skin == 0 and mesh_node[0].name == "hero"
    assert mesh_node[0].translation is None and mesh_node[0].rotation is None
    prim = g.meshes[0].primitives[0]
    mat = g.materials[prim.material]
    assert mat.name == "hero surface" and mat.pbrMetallicRoughness.roughnessFactor == 0.6
    assert len(prim.targets) == len(rig.corrective.basis)  # type: ignore[union-attr]
    # every motion animates every joint's rotation, the root's translation, the weights
    for a in g.animations:
        paths = sorted((c.target.node, c.target.path) for c in a.channels)
        want = sorted([(j, "rotation") for j in joints] + [(joints[0], "translation"),
                                                           (g.nodes.index(mesh_node[0]),
                                                            "weights")])
        assert paths == want
        assert {s.interpolation for s in a.samplers} == {"LINEAR"}
    # int16 rotations are smaller than float32 ones, quantised targets smaller still
    assert path.stat().st_size < rigged["rig-float"][2].stat().st_size
    assert "KHR_mesh_quantization" not in (g.extensionsUsed or [])
    sizes = [rigged[k][2].stat().st_size for k in ("rig", "rig-int16", "rig-int8")]
    assert sizes == sorted(sizes, reverse=True) and sizes[2] < sizes[0]
    q = Gltf(rigged["rig-int16"][2]).g
    assert q.extensionsRequired == ["KHR_mesh_quantization"]
    target = q.accessors[q.meshes[0].primitives[0].targets[0]["POSITION"]]
    assert target.componentType == 5122 and target.normalized


@pytest.mark.parametrize("label", ["rig", "rig-float", "rig-gltf", "z-cm", "source",
                                   "rig-int16", "rig-int8"])
def test_khronos_validator_reports_nothing(rigged: dict, label: str) -> None:
    report = _validate(rigged[label][2])
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    assert issues["numInfos"] == 0 and issues["numHints"] == 0, issues["messages"]
    assert report["info"]["animationCount"] == len(rigged[label][0].motions)


# ---------------------------------------------------------------------------- Blender
def blender_inspect(path: Path, tmp: Path, fps: float,
                    requests: list[str]) -> tuple[dict, dict[str, np.ndarray]]:
    """What Blender's glTF importer makes of `path`: blender_inspect.py's report and the
    evaluated mesh at each "MOTION:FRAME" request (Blender coordinates)."""
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("Debian's blender is not installed (scripts/test.sh installs it)")
    numpy_site = os.path.dirname(os.path.dirname(np.__file__))
    out_json, out_npz = tmp / f"{path.stem}.json", tmp / f"{path.stem}.npz"
    r = subprocess.run([blender, "-b", "--factory-startup", "--python",
                        str(Path(__file__).with_name("blender_inspect.py")), "--", str(path),
                        numpy_site, str(out_json), str(out_npz), repr(fps), *requests],
                       capture_output=True, text=True, timeout=300)
    assert "BLENDER_INSPECT_OK" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]
    with np.load(out_npz) as z:
        return json.loads(out_json.read_text()), {k: z[k] for k in z.files}


@pytest.mark.parametrize("label", ["rig", "rig-int16"])
def test_blender_shows_one_armature_with_the_hierarchy(rigged: dict, tmp_path: Path,
                                                       label: str) -> None:
    rig, _, path = rigged[label]
    requests = [f"{m}:{k}" for m in rig.motions for k in (0, rig.motions[m].num_frames // 2)]
    report, verts = blender_inspect(path, tmp_path, FPS, requests)
    (arma,) = report["armatures"]
    assert arma["object"] == "hero rig"
    sk = rig.skeleton
    names = [MIXAMO[DEEPMIMIC_LABELS[n]] for n in sk.names]
    bones = {b["name"]: b["parent"] for b in arma["bones"]}
    assert bones == {names[j]: (names[p] if p >= 0 else None) for j, p in
                     enumerate(sk.parents)}
    meshes = [o for o in report["objects"] if o["type"] == "MESH"]
    assert [(o["name"], o["parent"]) for o in meshes] == [("hero", "hero rig")]
    # animations by motion name: one NLA track per motion; Blender names its actions
    # "<animation>_<object>" ("walk_hero rig", and "walk_hero" for the shape keys)
    assert sorted(report["nla_tracks"]["hero rig"]) == sorted(rig.motions)
    assert sorted(report["actions"]) == sorted(
        [f"{m}_hero rig" for m in rig.motions] + [f"{m}_hero" for m in rig.motions])
    (mat,) = report["materials"]["hero"]
    assert mat["name"] == "hero surface"
    np.testing.assert_allclose(mat["color"], [0.80, 0.62, 0.52, 1.0], atol=1e-6)
    assert mat["roughness"] == pytest.approx(0.6) and mat["metallic"] == 0.0
    # and Blender plays it to the pose surface
    for req in requests:
        m, k = req.rsplit(":", 1)
        exp = expected(rig, m)
        err = float(np.abs(verts[req] - exp[int(k)] @ TO_BLENDER.T).max()) / diagonal(exp)
        assert err < TOL_INT16, f"Blender, {req}: {err:.2e} of the diagonal"


def test_blender_names_of_the_existing_export(dynsurf_character: Path, pca_character: Path,
                                              tmp_path: Path) -> None:
    """Issue 16: the non-rigged export's armature, actions, mesh and material carry names an
    artist reads (not `dynsurf_axis` / `walk_dynsurf_axis`), and the mesh a PBR material."""
    from dynsurf.bundle import load_character
    from dynsurf.deploy.glb import export_gltf

    for char_path in (dynsurf_character, pca_character):
        char = load_character(char_path)
        title = char_path.name.removesuffix(".character")
        path = export_gltf(char, tmp_path / f"{title}.glb").paths[0]
        report, _ = blender_inspect(path, tmp_path, char.fps, [])
        text = json.dumps(report)
        assert "dynsurf_axis" not in text and "dynsurf_root" not in text
        (mesh,) = [o for o in report["objects"] if o["type"] == "MESH"]
        assert mesh["name"] == title
        (mat,) = report["materials"][title]
        assert mat["name"] == f"{title} surface" and mat["roughness"] == pytest.approx(0.6)
        if char_path == dynsurf_character:  # a skin: one armature named after the character
            (arma,) = report["armatures"]
            assert arma["object"] == f"{title} rig"
            assert sorted(report["nla_tracks"][f"{title} rig"]) == sorted(char.motions)
            assert {f"{m}_{title} rig" for m in char.motions} <= set(report["actions"])
        else:
            assert not report["armatures"]
            # morph targets: the mesh object carries both the root motion and the shape keys,
            # so Blender makes "<motion>_<mesh>" twice (the second gets its ".001")
            assert sorted(report["actions"]) == sorted(
                [f"{m}_{title}" for m in char.motions] + [f"{m}_{title}.001"
                                                          for m in char.motions])


# ---------------------------------------------------------------------------- three.js
VENDOR = Path(__file__).resolve().parents[2] / "src" / "dynsurf" / "deploy" / "web" / "vendor"

PAGE = """<!doctype html><meta charset="utf-8"><title>rig</title>
<script type="importmap">
{ "imports": { "three": "./vendor/three/build/three.module.min.js",
               "three/addons/": "./vendor/three/examples/jsm/" } }
</script>
<script type="module">
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { retargetClip } from "three/addons/utils/SkeletonUtils.js";
const loaded = {};
const v = new THREE.Vector3();
window.rigLoad = async (url) => {
  const gltf = await new GLTFLoader().loadAsync(url);
  let mesh = null;
  gltf.scene.traverse((o) => { if (o.isSkinnedMesh) mesh = o; });
  loaded[url] = { gltf, mesh };
  const bones = mesh.skeleton.bones;
  return { clips: gltf.animations.map((c) => c.name), bones: bones.map((b) => b.name),
           parents: bones.map((b) => (b.parent && b.parent.isBone ? b.parent.name : null)),
           morphs: (mesh.morphTargetInfluences || []).length,
           material: [mesh.material.type, mesh.material.color.toArray(),
                      mesh.material.roughness] };
};
function play(root, clip, t) {
  const mixer = new THREE.AnimationMixer(root);
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
  mixer.setTime(t);
  return mixer;
}
// the skinned (morphs, then bones) world vertices of the file's own clip `name` at time t
window.rigVertices = (url, name, t) => {
  const { gltf, mesh } = loaded[url];
  play(gltf.scene, THREE.AnimationClip.findByName(gltf.animations, name), t);
  gltf.scene.updateMatrixWorld(true);
  const out = [];
  for (let i = 0; i < mesh.geometry.attributes.position.count; i++) {
    mesh.getVertexPosition(i, v);
    v.applyMatrix4(mesh.matrixWorld);
    out.push(v.x, v.y, v.z);
  }
  return out;
};
// retarget clip `name` of `srcUrl` onto `dstUrl` (names: target bone -> source bone) and
// return the target bones' world positions at each time
window.rigRetarget = (dstUrl, srcUrl, name, names, hip, times) => {
  const dst = loaded[dstUrl], src = loaded[srcUrl];
  const clip = THREE.AnimationClip.findByName(src.gltf.animations, name);
  const retargeted = retargetClip(dst.mesh, src.mesh, clip, { names, hip });
  const frames = [];
  for (const t of times) {
    play(dst.mesh, retargeted, t);
    dst.gltf.scene.updateMatrixWorld(true);
    frames.push(dst.mesh.skeleton.bones.map((b) => b.getWorldPosition(v).toArray()));
  }
  return { tracks: retargeted.tracks.length, frames };
};
window.rigReady = true;
</script>
"""


def test_threejs_skins_it_and_retargets_another_humanoid_onto_it(
        browser: object, rigged: dict, tmp_path: Path) -> None:
    if not (VENDOR / "three" / "examples" / "jsm" / "utils" / "SkeletonUtils.js").is_file():
        pytest.skip(f"three.js SkeletonUtils not vendored under {VENDOR}")
    site = tmp_path / "site"
    shutil.copytree(VENDOR, site / "vendor")
    (site / "index.html").write_text(PAGE)
    rig, _, hero = rigged["rig"]
    src, _, other = rigged["source"]
    shutil.copy(hero, site / "hero.glb")
    shutil.copy(other, site / "other.glb")
    from tests.deploy.conftest import serve_directory

    with serve_directory(site) as url:
        page = browser.new_page()  # type: ignore[attr-defined]
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url + "index.html")
        page.wait_for_function("window.rigReady === true", timeout=30_000)
        info = page.evaluate("(u) => window.rigLoad(u)", "hero.glb")
        sk = rig.skeleton
        names = [MIXAMO[DEEPMIMIC_LABELS[n]] for n in sk.names]
        assert info["clips"] == list(rig.motions) and info["bones"] == names
        assert info["parents"] == [names[p] if p >= 0 else None for p in sk.parents]
        assert info["morphs"] == 2 and info["material"][0] == "MeshStandardMaterial"
        assert info["material"][2] == pytest.approx(0.6)
        # three.js skins the file's own clips to the pose surface
        for m in rig.motions:
            exp = expected(rig, m)
            for k in (0, len(exp) // 2):
                got = np.asarray(page.evaluate("([u, m, t]) => window.rigVertices(u, m, t)",
                                               ["hero.glb", m, k / FPS])).reshape(-1, 3)
                err = float(np.abs(got - exp[k]).max()) / diagonal(exp)
                assert err < TOL_INT16, f"three.js, {m!r} keyframe {k}: {err:.2e}"
        # another humanoid (other joint names, 1.25x the proportions) retargeted by name
        sinfo = page.evaluate("(u) => window.rigLoad(u)", "other.glb")
        assert sinfo["bones"] == list(src.skeleton.names)
        mapping = {MIXAMO[DEEPMIMIC_LABELS[n]]: n for n in src.skeleton.names}
        T = src.motions["walk"].num_frames
        keys = [0, T // 4, T // 2, (3 * T) // 4]
        res = page.evaluate(
            "([d, s, n, map, hip, ts]) => window.rigRetarget(d, s, n, map, hip, ts)",
            ["hero.glb", "other.glb", "walk", mapping, "root", [k / FPS for k in keys]])
        assert res["tracks"] == sk.num_joints + 1  # every joint's rotation, the hip's position
        page.close()
    assert not errors, errors
    # the retargeted pose: the source's local rotations on the hero's own bones, the hip at
    # the source's hip, so hands and feet follow the source clip (not the rest pose)
    sp = src.motions["walk"]
    want_poses = Poses(sp.rotations[keys], sp.root[keys])
    _, want = forward_kinematics(sk, want_poses)
    got = np.asarray(res["frames"])  # (len(keys), J, 3)
    ends = [sk.index(n) for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")]
    np.testing.assert_allclose(got, want, atol=1e-3)
    rest = sk.rest_positions()
    moved = np.linalg.norm((got[:, ends] - got[:, :1]) - (rest[ends] - rest[0]), axis=-1)
    assert moved.max() > 0.1, "the retargeted hands and feet stay at rest"


# ---------------------------------------------------------------------------- the command
def test_cli_rig_export_and_its_refusals(dynsurf_character: Path, low_res_sample: Path,
                                         tmp_path: Path) -> None:
    from dynsurf.bundle import load_character

    runner = CliRunner()

    def refused(args: list[str], message: str) -> None:
        r = runner.invoke(app, ["export", *args])
        assert isinstance(r.exception, DynsurfError), r.output
        assert message in str(r.exception), str(r.exception)

    out = tmp_path / "c.glb"
    refused([str(dynsurf_character), "-o", str(out), "--rig"], "carries no rig")
    refused([str(dynsurf_character), "-o", str(out), "--rig", "--representation", "morph"],
            "--rig exports the character's skeleton")
    refused([str(low_res_sample), "-o", str(tmp_path / "s.npz"), "--format", "npz", "--rig"],
            "not a character bundle")
    assert not out.exists()
    # a character carrying a rig (the record `Character.rig` holds, from `dynsurf bundle
    # --rig`) exports it named after the bundle, in the character's axes and frame rate; here
    # the DeepMimic skeleton skinned by distance to the character's own first frame
    char = load_character(dynsurf_character)
    wrong, _ = deepmimic_rig({"walk": 6})
    char.rig = wrong  # type: ignore[attr-defined]
    with pytest.raises(DynsurfError, match="vertices, the character"):
        export_character_rig(char, out)
    assert not out.exists()
    m0 = char.motions[0]
    surface = char.codec.decode(char.latents[m0][:1])[0] + char.roots[m0][0]
    sk = wrong.skeleton
    sk = Skeleton(sk.names, sk.parents, np.vstack([char.roots[m0][:1], sk.offsets[1:]]),
                  sk.labels)
    motions = {m: deepmimic_poses("walk", 5) for m in char.motions}
    rig = Rig(sk, distance_skin(sk, surface), surface, motions, None, {})
    char.rig = rig  # type: ignore[attr-defined]
    res = export_character_rig(char, out)
    assert res.paths == [out] and res.animations == char.motions
    g = Gltf(out)
    assert g.g.nodes[0].name == f"{dynsurf_character.name.removesuffix('.character')} rig"
    up = TO_Y_UP[char.up_axis]
    for ai, m in enumerate(char.motions):
        exp = rig.pose_surface(rig.motions[m]).astype(np.float64) @ up.T
        err = float(np.abs(g.vertices(ai, 2) - exp[2]).max()) / diagonal(exp)
        assert err < TOL_INT16, f"{m!r}: {err:.2e}"
    with pytest.raises(DynsurfError, match="already exists"):
        export_character_rig(char, out)


def test_joint_names_are_engine_safe_and_unique() -> None:
    from dynsurf.deploy.glb_rig import joint_node_names

    sk = Skeleton(("pelvis", "Hips", "tail.1", "tail 1", "chest"), np.array([-1, 0, 0, 2, 0]),
                  np.zeros((5, 3)), ("hips", "", "", "", "chest"))
    # labelled joints take Mixamo names (chest is Spine with no spine joint); an unlabelled
    # joint named like one of them, or two that clean to the same name, stay distinct
    assert joint_node_names(sk) == ["Hips", "Hips_2", "tail_1", "tail_1_2", "Spine"]
    creature = Skeleton(("body", "leg_fl", "leg_fr"), np.array([-1, 0, 0]), np.zeros((3, 3)),
                        ("", "", ""))
    assert joint_node_names(creature) == ["body", "leg_fl", "leg_fr"]


def test_bad_requests_are_refused_before_anything_is_written(rigged: dict,
                                                             tmp_path: Path) -> None:
    rig, faces, _ = rigged["rig"]
    out = tmp_path / "x.glb"
    for bad_faces, message in [(faces + rig.num_vertices, "faces index vertices outside"),
                               (faces[:, :2], r"faces must be \(F, 3\)")]:
        with pytest.raises(DynsurfError, match=message):
            export_rigged_gltf(rig, bad_faces, out)
    with pytest.raises(DynsurfError, match="glTF only"):
        export_rigged_gltf(rig, faces, tmp_path / "x.fbx")
    with pytest.raises(DynsurfError, match="inside the character bundle"):
        export_rigged_gltf(rig, faces, tmp_path / "b.character" / "x.glb",
                           bundle=tmp_path / "b.character")
    nofps = Rig(rig.skeleton, rig.skin, rig.rest_vertices, rig.motions, None, {})
    with pytest.raises(DynsurfError, match="no frame rate"):
        export_rigged_gltf(nofps, faces, out)
    assert not list(tmp_path.iterdir())
    export_rigged_gltf(rig, faces, out)
    with pytest.raises(DynsurfError, match="already exists"):
        export_rigged_gltf(rig, faces, out)
    before = out.read_bytes()
    export_rigged_gltf(rig, faces, out, rotations="float32", overwrite=True)
    assert out.read_bytes() != before
