"""three.js (the vendored GLTFLoader, in Debian's Chromium) loads the exported GLB, plays every
clip with an AnimationMixer, and the skinned / morphed vertices it computes on the CPU
(Mesh.getVertexPosition: morph targets, then SkinnedMesh.applyBoneTransform) at keyframes
equal `codec.decode(latents) + root` in glTF space within 1e-5 of the diagonal; a
cross-fade of two morph-target clips is the Player's latent blend."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from dynsurf.bundle import load_character
from dynsurf.deploy.glb import export_gltf
from dynsurf.synth.blend import plan_edge
from tests.deploy.conftest import serve_directory
from tests.deploy.test_glb import TO_Y_UP, TOL, diagonal, expected_frames

pytestmark = pytest.mark.slow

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
// cross-fade: clip a at time ta with weight 1 - w, clip b at time tb with weight w
window.glbFade = (url, a, ta, b, tb, w) => {
  const { gltf, mesh, mixer } = loaded[url];
  mixer.stopAllAction();
  const acts = [[a, 1 - w], [b, w]].map(([name, weight]) => {
    const act = mixer.clipAction(THREE.AnimationClip.findByName(gltf.animations, name));
    act.reset(); act.setLoop(THREE.LoopOnce, 1); act.clampWhenFinished = true;
    act.setEffectiveWeight(weight); act.play();
    return act;
  });
  mixer.setTime(0);
  acts[0].time = ta; acts[1].time = tb;
  mixer.update(0);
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
        # morph targets: three.js's cross-fade of two clips (weights and root blended
        # linearly) is exactly the Player's latent blend at a real transition of the graph
        char = chars["pca"]
        g = char.graph
        blends = [e for e in range(len(g.edges)) if int(g.edges.kind[e]) == 2]
        assert blends
        edge = g.edge(blends[0])
        plan = plan_edge(edge)
        where = [(m, k) for m in char.motions for k in range(char.frames(m))]
        z, roots = char.all_latents(), char.all_roots()
        up = TO_Y_UP[char.up_axis]
        for t in range(len(plan)):
            s, tg, a = int(plan.source[t]), int(plan.target[t]), float(plan.weight[t])
            (ma, ka), (mb, kb) = where[s], where[tg]
            got = np.asarray(page.evaluate(
                "([u, a, ta, b, tb, w]) => window.glbFade(u, a, ta, b, tb, w)",
                ["pca.glb", ma, ka / char.fps, mb, kb / char.fps, a]), np.float64)
            zb = (1 - a) * z[s].astype(np.float64) + a * z[tg]
            want = (char.codec.decode(zb[None].astype(np.float32))[0]
                    + (1 - a) * roots[s] + a * roots[tg]) @ up.T
            err = float(np.abs(got.reshape(-1, 3) - want).max()) / diagonal(want[None])
            assert err < TOL, f"three.js cross-fade, blend frame {t} (weight {a:.2f}): {err:.2e}"
        page.close()
        assert not errors, errors
