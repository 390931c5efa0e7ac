// The page's test API (window.dynsurf, documented in app.js and docs/web.md), on the app
// state of app.js `init`: used by the tests and benchmarks, never by the page itself.

import * as THREE from "three";
import { runScript, worldVertices } from "./script.js";
import { stopCircling, viewHeading } from "./handlers.js";
import { update } from "./animate.js";

/** The API before the page is ready, and how to settle its `ready` promise (with the first
 *  frame, or the error that stopped the page): {api, resolveReady, rejectReady}. */
export function placeholderApi() {
  let resolveReady, rejectReady;
  const ready = new Promise((res, rej) => { resolveReady = res; rejectReady = rej; });
  const api = {
    ready,
    script: () => { throw new Error("dynsurf: not ready yet (await window.dynsurf.ready)"); },
    vertices: () => { throw new Error("dynsurf: run window.dynsurf.script(...) first"); },
    stats: () => ({ fps: 0, updateMicros: 0, stepMicros: 0, showMicros: 0, count: 0, gl: "",
      frames: 0 }),
    state: () => ({}),
  };
  return { api, resolveReady, rejectReady };
}

/** Install the full API on `api` (placeholderApi's object) for `app`. */
export function installApi(api, app) {
  const { character, crowd, stage, meshes } = app;
  const { lead, frames, count } = crowd;
  const motions = character.motions;
  const canvas = stage.renderer.domElement;
  let lastScript = null;
  const frameOf = (i) => {
    if (!lastScript) throw new Error("dynsurf: run window.dynsurf.script(...) first");
    if (!(Number.isInteger(i) && i >= 0 && i < lastScript.length)) {
      throw new Error(`dynsurf: frame ${i} out of range `
        + `(the last script has ${lastScript.length})`);
    }
    return lastScript[i];
  };
  api.script = (text, fps) => {
    lastScript = runScript(character, text, fps);
    return lastScript.map((f) => ({ motion: f.motion, node: f.node, latent: Array.from(f.latent),
      position: Array.from(f.position), yaw: f.yaw }));
  };
  api.vertices = (i) => Array.from(worldVertices(character, frameOf(i)));
  // a still of frame i of the last script on the lead (the others hidden), drawn by the GPU
  // decoder, with the CPU's world vertices of that frame projected by the same camera:
  // {xy: [x0, y0, ...] CSS pixels, depth: [...] view depth, width, height}
  api.show = (i) => {
    const f = frameOf(i);
    app.frozen = true;
    meshes.forEach((m, c) => { m.mesh.visible = c === 0; });
    meshes[0].show(f);
    frames[0] = f;
    app.camera.centreOn(f.position);
    stage.setFocus(app.camera.target);
    stage.controls.update();
    stage.camera.updateMatrixWorld();
    stage.render();
    const v = worldVertices(character, f);
    const n = v.length / 3;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    const xy = new Array(2 * n), depth = new Array(n);
    const p = new THREE.Vector3();
    for (let k = 0; k < n; k++) {
      p.set(v[3 * k], v[3 * k + 1], v[3 * k + 2]).applyMatrix4(stage.toYUp);
      depth[k] = -p.clone().applyMatrix4(stage.camera.matrixWorldInverse).z;
      p.project(stage.camera);
      xy[2 * k] = (p.x + 1) * 0.5 * w;
      xy[2 * k + 1] = (1 - p.y) * 0.5 * h;
    }
    return { xy, depth, width: w, height: h };
  };
  const point = new THREE.Vector3();
  api.screen = (pts) => {
    stage.camera.updateMatrixWorld();
    const w = canvas.clientWidth, h = canvas.clientHeight;
    return pts.map((q) => {
      stage.toWorld(crowd.fromGround(q), point);
      point.y = stage.groundY;
      point.project(stage.camera);
      if (!(Math.abs(point.z) <= 1)) return null; // behind the camera or past its far plane
      return [(point.x + 1) * 0.5 * w, (1 - point.y) * 0.5 * h];
    });
  };
  api.waypoints = () => app.pathPoints.map((q) => [...q]);
  api.crowd = () => ({ gap: crowd.gap, positions: crowd.positions() });
  api.stats = () => ({ ...app.timing.readout, count, gl: app.gl, frames: app.timing.drawn,
    drawCalls: stage.renderer.info.render.calls, meshes: meshes.length });
  // the per-frame JavaScript work (every player steps once, then bones + upload for each
  // mesh) repeated `frames` times back to back: microseconds per character per frame,
  // measured over many frames (the page's clock is too coarse for one)
  api.measureUpdate = (n = 200) => {
    const t0 = performance.now();
    for (let r = 0; r < n; r++) update(app, 1);
    const t1 = performance.now();
    return (1000 * (t1 - t0)) / (n * count);
  };
  api.steer = (s, h) => { stopCircling(app); app.controls.release(); lead.steer(s, h); };
  api.stop = () => { app.controls.release(); lead.stop(); };
  api.steerState = () => ({ heading: lead.heading, viewHeading: viewHeading(app),
    steering: lead.steering, family: frames[0].family, notes: [...lead.steerNotes],
    controls: app.controls.state() });
  api.state = () => ({ motion: frames[0].motion, state: frames[0].state,
    targetMotion: frames[0].targetMotion, playing: app.playing, following: lead.following, count,
    motions: [...motions],
    position: Array.from(frames[0].position) });
}
