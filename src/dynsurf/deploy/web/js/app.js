// The dynsurf web player: loads SITE/character/, runs one Player per drawn character (the
// JavaScript port of dynsurf.synth.player.Player), decodes on the GPU (render.js) and wires
// the control panel (ui.js). URL options: ?count=N draws a crowd of N characters with
// independent players; ?fps=F sets the players' output rate (default 60: latent upsampling;
// the range is the CLI's --fps, shipped in the assets, and a rate outside it is refused);
// ?shadows=0 turns the shadow off (cheaper on slow or software GL). A bad value stops the page
// with one message naming it (no stack: that goes to the console).
//
// Test API (docs/web.md), used by the tests and benchmarks:
//   window.dynsurf.ready          Promise, resolves once the first frame is drawn
//   window.dynsurf.script(t, fps) frames of the `dynsurf render --script` language t, run
//                                 from a fresh reset: [{motion, node, latent, position, yaw}]
//   window.dynsurf.vertices(i)    world vertices (flat [x, y, z, ...], data coordinates) of
//                                 frame i of the last script, on the CPU
//   window.dynsurf.stats()        {fps, updateMicros, stepMicros, showMicros, count, gl, frames,
//                                  drawCalls, meshes}
//   window.dynsurf.measureUpdate(n) microseconds per character per frame of n frames' updates
//   window.dynsurf.state()        {motion, state, targetMotion, playing, following, count,
//                                  motions, position} of the lead character
//   window.dynsurf.show(i)        a still of script frame i (GPU decode) + the CPU vertices
//                                  projected by the same camera: {xy, depth, width, height}
//   window.dynsurf.screen(pts)    CSS pixels [[x, y] | null, ...] of ground points [[a, b], ...]
//                                 as the camera now draws them
//   window.dynsurf.waypoints()    the path points clicked so far, ground [[a, b], ...]
//   window.dynsurf.crowd()        {gap, positions: [[a, b], ...]}: every character's ground
//                                 position and the least distance kept between two of them
//   window.dynsurf.steer(s, h)    Player.steer of the lead: speed s (units/s), world heading h
//                                  (degrees counter-clockwise seen from above); stop() stops
//   window.dynsurf.steerState()   {heading, viewHeading, steering, family, notes, controls}

import * as THREE from "three";
import { loadCharacter } from "./character.js";
import { UnreachableError } from "./graph.js";
import { Player } from "./player.js";
import { runScript, worldVertices } from "./script.js";
import { CharacterMesh, characterGeometry, frameColour, groundBasis, Stage } from "./render.js";
import { Panel, showError } from "./ui.js";
import { SteerControls } from "./controls.js";

const MAX_COUNT = 1000;
const CAMERA_LAG_S = 0.5; // the follow camera's time constant
const VELOCITY_SMOOTHING_S = 0.3; // of the lead's velocity estimate (the gait's sway averaged)
const READOUT_PERIOD_S = 0.5;
const CROWD_CHANGE_S = [3, 8]; // crowd members pick a new motion this often (seconds)
const CIRCLE_RADIUS = 2.0; // of the "walk in circles" path, in character heights (as the viewer)
const CROWD_GAP = 0.5; // crowd members keep at least this far apart, in character heights
const PANEL_MARGIN = 10; // CSS pixels between the panel and the canvas' right edge

/** Points [[x, y], ...] of a counter-clockwise arc (viewer_scene.circle_arc). */
function circleArc(centre, radius, start, sweep, points = 30) {
  const out = [];
  for (let i = 0; i < points; i++) {
    const a = start + (sweep * i) / (points - 1);
    out.push([centre[0] + radius * Math.cos(a), centre[1] + radius * Math.sin(a)]);
  }
  return out;
}

/** A refused page address: its message is all the page shows. */
class AddressError extends Error {}

function intParam(params, name, fallback, lo, hi) {
  const raw = params.get(name);
  if (raw === null || raw === "") return fallback;
  const v = Number(raw);
  if (!Number.isFinite(v)) {
    throw new AddressError(`?${name}=${raw} is not a number: use a whole number from ${lo} to `
      + `${hi}, e.g. ?${name}=${fallback}, or leave it out`);
  }
  return Math.min(hi, Math.max(lo, Math.round(v)));
}

/** `?fps=F`: any rate in the assets' output range `fps` {min, max, default} (the CLI's --fps
 *  range, dynsurf.values.OUTPUT_FPS), whole or not; outside it refused with the CLI's words,
 *  never clamped. */
function fpsParam(params, fps) {
  const raw = params.get("fps");
  if (raw === null || raw === "") return fps.default;
  const v = Number(raw);
  if (!Number.isFinite(v)) {
    throw new AddressError(`?fps=${raw} is not a number: use a rate from ${fps.min} to `
      + `${fps.max}, e.g. ?fps=${fps.default}, or leave it out`);
  }
  if (v < fps.min || v > fps.max) {
    throw new AddressError(`?fps=${raw} is refused: fps must be between ${fps.min} and `
      + `${fps.max}, got ${v} (as dynsurf play --fps)`);
  }
  return v;
}

/** The page's URL options, all checked before the page is built; `fps` is the character
 *  assets' output rate range {min, max, default}. */
function readOptions(search, fps) {
  const params = new URLSearchParams(search);
  return {
    count: intParam(params, "count", 1, 1, MAX_COUNT),
    fps: fpsParam(params, fps),
    shadows: intParam(params, "shadows", 1, 0, 1) === 1,
  };
}

/** Push crowd members apart so no two stand closer than `gap` (ground units): each close
 *  pair moves apart along the line between them, half each (the lead, index 0, the panel's
 *  character, does not move: the other takes all of it). A grid of `gap`-sized cells finds
 *  the pairs, so a frame costs O(count). `ground` [[a, b], ...] is updated in place; the
 *  returned moves [[da, db], ...] are what each member's offset must add. */
function separate(ground, gap, passes = 3) {
  const n = ground.length;
  const moves = ground.map(() => [0, 0]);
  for (let pass = 0; pass < passes; pass++) {
    const cells = new Map();
    const key = (i, j) => `${i},${j}`;
    ground.forEach(([a, b], c) => {
      const k = key(Math.floor(a / gap), Math.floor(b / gap));
      if (!cells.has(k)) cells.set(k, []);
      cells.get(k).push(c);
    });
    let moved = false;
    for (let c = 0; c < n; c++) {
      const ci = Math.floor(ground[c][0] / gap), cj = Math.floor(ground[c][1] / gap);
      for (let di = -1; di <= 1; di++) {
        for (let dj = -1; dj <= 1; dj++) {
          for (const d of cells.get(key(ci + di, cj + dj)) || []) {
            if (d <= c) continue;
            let da = ground[d][0] - ground[c][0], db = ground[d][1] - ground[c][1];
            let dist = Math.hypot(da, db);
            if (dist >= gap) continue;
            if (dist < 1e-9) { // on top of each other: apart along a fixed direction
              const t = 2.399963 * (c + 1);
              da = Math.cos(t); db = Math.sin(t); dist = 1e-9;
            } else {
              da /= dist; db /= dist;
            }
            const push = gap - dist;
            const share = c === 0 ? 0 : 0.5; // c's share; c < d, so only c can be the lead
            for (const [who, sign, part] of [[c, -1, share], [d, 1, 1 - share]]) {
              ground[who][0] += sign * part * push * da;
              ground[who][1] += sign * part * push * db;
              moves[who][0] += sign * part * push * da;
              moves[who][1] += sign * part * push * db;
            }
            moved = true;
          }
        }
      }
    }
    if (!moved) break;
  }
  return moves;
}

// a small seeded generator: a crowd looks the same on every load (mulberry32)
function rng(seed) {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

let resolveReady, rejectReady;
const ready = new Promise((res, rej) => { resolveReady = res; rejectReady = rej; });
const api = {
  ready,
  script: () => { throw new Error("dynsurf: not ready yet (await window.dynsurf.ready)"); },
  vertices: () => { throw new Error("dynsurf: run window.dynsurf.script(...) first"); },
  stats: () => ({ fps: 0, updateMicros: 0, stepMicros: 0, showMicros: 0, count: 0, gl: "", frames: 0 }),
  state: () => ({}),
};
window.dynsurf = api;

/** Crowd offsets in data coordinates: a square grid on the ground, centred on the lead
 *  (index 0, the cell nearest the middle), the others in order of distance from it. */
function crowdOffsets(count, upAxis, spacing) {
  const [h1, h2] = groundBasis(upAxis);
  const side = Math.ceil(Math.sqrt(count));
  const cells = [];
  for (let i = 0; i < side * side; i++) {
    cells.push([(i % side) - (side - 1) / 2, Math.floor(i / side) - (side - 1) / 2]);
  }
  cells.sort((p, q) => (p[0] ** 2 + p[1] ** 2) - (q[0] ** 2 + q[1] ** 2) || p[1] - q[1] || p[0] - q[0]);
  const lead = cells[0];
  return cells.slice(0, count).map(([a, b]) => [0, 1, 2].map(
    (k) => ((a - lead[0]) * h1[k] + (b - lead[1]) * h2[k]) * spacing));
}

async function main() {
  const character = await loadCharacter("character/");
  const { count, fps: outFps, shadows } = readOptions(window.location.search, character.ui.fps);
  const motions = character.motions;

  // the lead (index 0) is the one the panel drives and the camera follows
  const random = rng(12345);
  const players = [];
  const frames = [];
  for (let i = 0; i < count; i++) {
    const p = new Player(character, { fps: outFps });
    p.reset(motions[i % motions.length]);
    let f = p.step();
    // crowd members start at different moments of their motion
    const skip = i === 0 ? 0 : Math.floor(random() * character.frames[motions[i % motions.length]]);
    for (let s = 0; s < skip; s++) f = p.step();
    players.push(p);
    frames.push(f);
  }
  const first = worldVertices(character, frames[0]);
  const up = "xyz".indexOf(character.upAxis);
  let lo = Infinity, hi = -Infinity;
  for (let i = up; i < first.length; i += 3) {
    lo = Math.min(lo, first[i]);
    hi = Math.max(hi, first[i]);
  }
  const size = Math.max(hi - lo, 1e-6);

  const view = document.getElementById("view");
  const stage = new Stage(view, { upAxis: character.upAxis, groundHeight: lo, size, shadows });
  // frame the free part of the canvas: the followed character stays clear of the panel
  const panelBox = document.getElementById("panel");
  const inset = () => stage.setInset(panelBox.offsetWidth + PANEL_MARGIN);
  inset();
  window.addEventListener("resize", inset);
  const geometry = characterGeometry(character);
  const offsets = crowdOffsets(count, character.upAxis, 1.0 * size);
  const meshes = offsets.map((o) => new CharacterMesh(stage, character, geometry, o));
  if (count > 1) stage.zoom(Math.min(Math.sqrt(count) * 0.6, 8)); // frame the crowd
  meshes.forEach((m, i) => m.show(frames[i]));
  const nextChange = players.map(() => CROWD_CHANGE_S[0] + random() * (CROWD_CHANGE_S[1] - CROWD_CHANGE_S[0]));

  let playing = true;
  let speed = 1.0;
  let follow = true;
  let drawing = false;
  let pathPoints = [];
  const lead = players[0];

  const [h1, h2] = groundBasis(character.upAxis);
  const toGround = (p) => [p[0] * h1[0] + p[1] * h1[1] + p[2] * h1[2],
    p[0] * h2[0] + p[1] * h2[1] + p[2] * h2[2]];
  const leadGround = () => toGround(frames[0].position);
  // every member's ground position (its player's root plus its offset in the crowd)
  const crowdGround = () => frames.map((f, c) => toGround([0, 1, 2].map(
    (k) => f.position[k] + offsets[c][k])));
  const gap = CROWD_GAP * size;
  const keepApart = () => {
    if (count < 2) return;
    const moves = separate(crowdGround(), gap);
    moves.forEach(([da, db], c) => {
      if (da === 0 && db === 0) return;
      for (let k = 0; k < 3; k++) offsets[c][k] += da * h1[k] + db * h2[k];
    });
  };

  // paths are walked in "walk" if there is one, else the current motion (as `dynsurf play`)
  const pathMotion = () => (motions.includes("walk") ? "walk" : lead.currentMotion);
  let circle = null; // {centre, radius} while walking in circles
  const nextLap = () => {
    // a lap is 90% of the circle: a path that ends where it starts would be done at once
    const here = leadGround();
    const start = Math.atan2(here[1] - circle.centre[1], here[0] - circle.centre[0]);
    const arc = circleArc(circle.centre, circle.radius, start, 0.9 * 2 * Math.PI);
    lead.follow(arc, motions.includes("jump") ? [[0.5, "jump"]] : [], { motion: pathMotion() });
  };
  const stopCircling = () => {
    if (circle === null) return;
    circle = null;
    panel.setCircling(false);
    stage.drawPath([]);
  };

  const panel = new Panel(character, {
    motion: (m) => { stopCircling(); controls.release(); lead.request(m); },
    togglePlay: () => { playing = !playing; return playing; },
    reset: () => {
      stopCircling();
      players.forEach((p, i) => p.reset(motions[i % motions.length]));
      pathPoints = [];
      stage.drawPath([]);
    },
    speed: (v) => { speed = v; },
    follow: (on) => { follow = on; },
    // while points are being clicked the camera holds still, so each lands (and stays)
    // under the pointer; following resumes when drawing stops
    drawing: (on) => { drawing = on; },
    followPath: () => {
      if (!pathPoints.length) throw new Error("click the ground to add points first");
      stopCircling();
      const pts = [leadGround(), ...pathPoints];
      controls.release();
      lead.follow(pts, [], { motion: pathMotion() });
      stage.drawPath(pts);
      pathPoints = [];
    },
    clearPath: () => { pathPoints = []; stage.drawPath([]); },
    circle: () => {
      if (circle !== null) {
        stopCircling();
        return false;
      }
      const start = leadGround();
      const radius = CIRCLE_RADIUS * size;
      circle = { centre: [start[0] - radius, start[1]], radius };
      try {
        nextLap();
      } catch (e) {
        circle = null;
        throw e;
      }
      stage.drawPath(circleArc(circle.centre, radius, 0, 2 * Math.PI, 65));
      return true;
    },
    count: (n) => {
      const q = new URLSearchParams(window.location.search);
      q.set("count", String(n));
      window.location.search = q.toString();
    },
  }, { count });

  // WASD / arrows / gamepad steering of the lead (controls.js), relative to the camera's view
  const viewHeading = () => {
    const d = new THREE.Vector3().subVectors(stage.controls.target, stage.camera.position)
      .applyMatrix4(stage.fromYUp);
    const [h1, h2] = groundBasis(character.upAxis);
    const a = d.x * h1[0] + d.y * h1[1] + d.z * h1[2], b = d.x * h2[0] + d.y * h2[1] + d.z * h2[2];
    return Math.atan2(b, a) * (180 / Math.PI);
  };
  const controls = new SteerControls(lead, { viewHeading, message: (t) => panel.message(t) });

  // path drawing: a click (not a drag that orbits) on the ground adds a waypoint
  const canvas = stage.renderer.domElement;
  let down = null;
  canvas.addEventListener("pointerdown", (e) => { down = [e.clientX, e.clientY]; });
  canvas.addEventListener("pointerup", (e) => {
    if (!drawing || !down || Math.hypot(e.clientX - down[0], e.clientY - down[1]) > 5) return;
    const hit = stage.groundHit(e.clientX, e.clientY);
    if (hit) {
      pathPoints.push(hit);
      stage.drawPath(pathPoints);
    }
  });

  // timing: per character and output frame, step (Player.step) and show (bones + upload)
  const shown = [];
  let stepMs = 0, showMs = 0, steps = 0, shows = 0;
  let readout = { fps: 0, updateMicros: 0, stepMicros: 0, showMicros: 0 };
  let lastReadout = performance.now();
  let drawn = 0;
  const gl = stage.glName();
  const colour = new THREE.Color();

  const focus = new THREE.Vector3();
  const target = new THREE.Vector3();
  const delta = new THREE.Vector3();
  const leadWorld = () => stage.toWorld(
    [0, 1, 2].map((k) => frames[0].position[k] + offsets[0][k]), target);
  leadWorld();
  stage.pan(delta.set(target.x - stage.controls.target.x, 0, target.z - stage.controls.target.z));
  // the lead's ground velocity (three.js x, z per second), smoothed: the camera eases towards
  // where the lead will be one time constant from now, so a moving lead stays centred (an
  // eased camera aimed at the lead itself trails it by speed x lag: a runner, 2 m behind,
  // ended up under the panel)
  const lastLead = target.clone();
  const velocity = new THREE.Vector3();
  const step = new THREE.Vector3();
  stage.setFocus(target);

  // one output frame (n player steps, the last one shown) for every character
  const update = (n) => {
    const t0 = performance.now();
    for (let c = 0; c < count; c++) {
      const p = players[c];
      if (c > 0) {
        nextChange[c] -= n / outFps;
        if (nextChange[c] <= 0) {
          nextChange[c] = CROWD_CHANGE_S[0] + random() * (CROWD_CHANGE_S[1] - CROWD_CHANGE_S[0]);
          const m = motions[Math.floor(random() * motions.length)];
          try {
            p.request(m);
          } catch (e) { // a motion this member cannot reach from here: it keeps going
            if (!(e instanceof UnreachableError)) throw e;
          }
        }
      }
      let f = frames[c];
      for (let s = 0; s < n; s++) f = p.step();
      frames[c] = f;
    }
    keepApart();
    const t1 = performance.now();
    for (let c = 0; c < count; c++) meshes[c].show(frames[c]);
    const t2 = performance.now();
    stepMs += t1 - t0;
    steps += n * count;
    showMs += t2 - t1;
    shows += count;
  };

  let owed = 0;
  let last = performance.now();
  let frozen = false; // api.show(i): a still of one script frame, nothing moves
  const tick = (now) => {
    requestAnimationFrame(tick);
    if (frozen) {
      stage.render();
      return;
    }
    const dt = Math.min(Math.max((now - last) / 1000, 0), 0.25);
    last = now;
    try {
      controls.update();
    } catch (e) {
      panel.message(e && e.message ? e.message : String(e));
    }
    if (playing) {
      owed += speed * outFps * dt;
      const n = Math.floor(owed);
      owed -= n;
      if (n > 0) {
        try {
          update(n);
        } catch (e) { // a broken player must not spin: stop, and say so (as `dynsurf play`)
          playing = false;
          panel.setPlaying(false);
          panel.message(`playback stopped: ${e && e.message ? e.message : e}`);
          console.error(e);
        }
      }
    }
    leadWorld();
    if (dt > 0) {
      step.subVectors(target, lastLead).divideScalar(dt).setY(0);
      // a jump (reset, a new path's start) is no velocity
      if (step.length() > 4 * size) step.set(0, 0, 0);
      velocity.lerp(step, 1 - Math.exp(-dt / VELOCITY_SMOOTHING_S));
    }
    lastLead.copy(target);
    if (follow && !drawing) {
      const a = 1 - Math.exp(-dt / CAMERA_LAG_S);
      const aimX = target.x + velocity.x * CAMERA_LAG_S, aimZ = target.z + velocity.z * CAMERA_LAG_S;
      delta.set((aimX - stage.controls.target.x) * a, 0, (aimZ - stage.controls.target.z) * a);
      stage.pan(delta);
    }
    focus.set(stage.controls.target.x, 0, stage.controls.target.z);
    stage.setFocus(focus);
    stage.controls.update();
    stage.render();
    drawn += 1;
    shown.push(now);
    // the last second of frames, or the last five seconds on a slow GL (at least two frames)
    while (shown.length > 2 && shown[0] < now - (shown.length > 30 ? 1000 : 5000)) shown.shift();
    if (now - lastReadout > READOUT_PERIOD_S * 1000) {
      lastReadout = now;
      if (circle !== null && playing && lead.following === false) {
        try {
          nextLap();
        } catch (e) {
          stopCircling();
          panel.message(e && e.message ? e.message : String(e));
        }
      }
      const fps = shown.length >= 2 ? (shown.length - 1) / ((shown[shown.length - 1] - shown[0]) / 1000) : 0;
      const stepMicros = steps ? (1000 * stepMs) / steps : 0;
      const showMicros = shows ? (1000 * showMs) / shows : 0;
      readout = { fps, updateMicros: stepMicros + showMicros, stepMicros, showMicros };
      stepMs = showMs = 0;
      steps = shows = 0;
      panel.fps(`page: ${fps.toFixed(1)} fps · update ${readout.updateMicros.toFixed(1)} µs`
        + `/character · ${count} character${count === 1 ? "" : "s"}`);
    }
    panel.status(frames[0], `#${frameColour(frames[0], character.colors, colour).getHexString()}`,
      lead.following);
  };

  let lastScript = null;
  api.script = (text, fps) => {
    lastScript = runScript(character, text, fps);
    return lastScript.map((f) => ({ motion: f.motion, node: f.node, latent: Array.from(f.latent),
      position: Array.from(f.position), yaw: f.yaw }));
  };
  api.vertices = (i) => {
    if (!lastScript) throw new Error("dynsurf: run window.dynsurf.script(...) first");
    if (!(Number.isInteger(i) && i >= 0 && i < lastScript.length)) {
      throw new Error(`dynsurf: frame ${i} out of range (the last script has ${lastScript.length})`);
    }
    return Array.from(worldVertices(character, lastScript[i]));
  };
  // a still of frame i of the last script on the lead (the others hidden), drawn by the GPU
  // decoder, with the CPU's world vertices of that frame projected by the same camera:
  // {xy: [x0, y0, ...] CSS pixels, depth: [...] view depth, width, height}
  api.show = (i) => {
    if (!lastScript) throw new Error("dynsurf: run window.dynsurf.script(...) first");
    if (!(Number.isInteger(i) && i >= 0 && i < lastScript.length)) {
      throw new Error(`dynsurf: frame ${i} out of range (the last script has ${lastScript.length})`);
    }
    frozen = true;
    const f = lastScript[i];
    meshes.forEach((m, c) => { m.mesh.visible = c === 0; });
    meshes[0].show(f);
    frames[0] = f;
    stage.toWorld(f.position, target);
    stage.pan(delta.set(target.x - stage.controls.target.x, 0, target.z - stage.controls.target.z));
    stage.setFocus(target);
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
    return pts.map(([a, b]) => {
      stage.toWorld([0, 1, 2].map((k) => a * h1[k] + b * h2[k]), point);
      point.y = stage.groundY;
      point.project(stage.camera);
      if (!(Math.abs(point.z) <= 1)) return null; // behind the camera or past its far plane
      return [(point.x + 1) * 0.5 * w, (1 - point.y) * 0.5 * h];
    });
  };
  api.waypoints = () => pathPoints.map((q) => [...q]);
  api.crowd = () => ({ gap, positions: crowdGround() });
  api.stats = () => ({ ...readout, count, gl, frames: drawn,
    drawCalls: stage.renderer.info.render.calls, meshes: meshes.length });
  // the per-frame JavaScript work (every player steps once, then bones + upload for each
  // mesh) repeated `frames` times back to back: microseconds per character per frame,
  // measured over many frames (the page's clock is too coarse for one)
  api.measureUpdate = (n = 200) => {
    const t0 = performance.now();
    for (let r = 0; r < n; r++) update(1);
    const t1 = performance.now();
    return (1000 * (t1 - t0)) / (n * count);
  };
  api.steer = (s, h) => { stopCircling(); controls.release(); lead.steer(s, h); };
  api.stop = () => { controls.release(); lead.stop(); };
  api.steerState = () => ({ heading: lead.heading, viewHeading: viewHeading(),
    steering: lead.steering, family: frames[0].family, notes: [...lead.steerNotes],
    controls: controls.state() });
  api.state = () => ({ motion: frames[0].motion, state: frames[0].state,
    targetMotion: frames[0].targetMotion, playing, following: lead.following, count,
    motions: [...motions],
    position: Array.from(frames[0].position) });

  stage.render();
  requestAnimationFrame(tick);
  resolveReady({ motions: [...motions], count, gl, decoder: character.decoder.kind });
}

main().catch((e) => {
  // the page shows the message alone; the stack (for a developer) goes to the console
  showError(e instanceof AddressError ? e.message : `${e && e.message ? e.message : e}`);
  console.error(e);
  rejectReady(e);
});
