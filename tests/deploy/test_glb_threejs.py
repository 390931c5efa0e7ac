"""three.js (the vendored GLTFLoader, in Debian's Chromium) loads the exported GLB, plays every
clip with an AnimationMixer, and the skinned / morphed vertices it computes on the CPU
(Mesh.getVertexPosition: morph targets, then SkinnedMesh.applyBoneTransform) at keyframes
equal `codec.decode(latents) + root` in glTF space within 1e-5 of the diagonal."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from dynsurf.bundle import load_character
from dynsurf.deploy.glb import export_gltf
from tests.deploy.conftest import serve_directory
from tests.deploy.test_glb import TOL, diagonal, expected_frames

VENDOR = Path(__file__).resolve().parents[2] / "src" / "dynsurf" / "deploy" / "web" / "vendor"

PAGE = """<!doctype html><meta charset="utf-8"><title>glb</title>
<script type="importmap">
{ "imports": { "three": "./vendor/three/build/three.module.min.js",
               "three/addons/": "./vendor/three/examples/jsm/" } }
</script>
<script type="module">
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
const loaded = {};
window.glbLoad = async (url) => {
  const gltf = await new GLTFLoader().loadAsync(url);
  let mesh = null;
  gltf.scene.traverse((o) => { if (o.isMesh) mesh = o; });
  const mixer = new THREE.AnimationMixer(gltf.scene);
  loaded[url] = { gltf, mesh, mixer };
  return { clips: gltf.animations.map((c) => [c.name, c.duration, c.tracks.length]),
           skinned: !!mesh.isSkinnedMesh, vertices: mesh.geometry.attributes.position.count };
};
// play clip `name` and stop at time t; world positions of every vertex (x, y, z flattened)
window.glbVertices = (url, name, t) => {
  const { gltf, mesh, mixer } = loaded[url];
  mixer.stopAllAction();
  const clip = THREE.AnimationClip.findByName(gltf.animations, name);
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.reset().play();
  mixer.setTime(t);
  gltf.scene.updateMatrixWorld(true);
  const v = new THREE.Vector3(), out = [];
  for (let i = 0; i < mesh.geometry.attributes.position.count; i++) {
    mesh.getVertexPosition(i, v);
    v.applyMatrix4(mesh.matrixWorld);
    out.push(v.x, v.y, v.z);
  }
  return out;
};
window.glbReady = true;
</script>
"""


def test_threejs_plays_every_clip_and_matches_the_decode(
        browser: object, dynsurf_character: Path, pca_character: Path, tmp_path: Path) -> None:
    if not (VENDOR / "three" / "examples" / "jsm" / "loaders" / "GLTFLoader.js").is_file():
        pytest.skip(f"three.js GLTFLoader not vendored under {VENDOR}")
    site = tmp_path / "site"
    shutil.copytree(VENDOR, site / "vendor")
    (site / "index.html").write_text(PAGE)
    chars = {"skin": load_character(dynsurf_character), "pca": load_character(pca_character)}
    for label, char in chars.items():
        export_gltf(char, site / f"{label}.glb")
    with serve_directory(site) as url:
        page = browser.new_page()  # type: ignore[attr-defined]
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url + "index.html")
        page.wait_for_function("window.glbReady === true", timeout=30_000)
        for label, char in chars.items():
            info = page.evaluate("(u) => window.glbLoad(u)", f"{label}.glb")
            assert [c[0] for c in info["clips"]] == char.motions
            assert info["skinned"] is (label == "skin")
            assert info["vertices"] == char.num_vertices
            for m in char.motions:
                exp = expected_frames(char, m)
                T = len(exp)
                for k in (0, T // 3, T - 1):
                    got = np.asarray(page.evaluate(
                        "([u, m, t]) => window.glbVertices(u, m, t)",
                        [f"{label}.glb", m, k / char.fps]), np.float64).reshape(-1, 3)
                    err = float(np.abs(got - exp[k]).max()) / diagonal(exp)
                    assert err < TOL, f"three.js, {label} {m!r} keyframe {k}: {err:.2e}"
        page.close()
        assert not errors, errors
