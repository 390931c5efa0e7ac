// The dynsurf web player: loads SITE/character/, runs one Player per drawn character (the
// JavaScript port of dynsurf.synth.player.Player, crowd.js), decodes on the GPU (render.js)
// and wires the control panel (ui.js). This module is the entry: `init` builds the app state
// (one object every other part works on), handlers.js wires the inputs to it, animate.js runs
// the display loop and api.js the test API. The UI rules (follow camera, circles, path motion,
// fps range) come from the assets (ui_rules.js). URL options: ?count=N draws a crowd of N
// characters with independent players; ?fps=F sets the players' output rate (the assets' fps
// range and default: 60, latent upsampling; a rate outside the range, the CLI's --fps, is
// refused, never clamped); ?shadows=0 turns the shadow off (cheaper on slow
// or software GL). A bad value stops the page with one message naming it (no stack: that goes
// to the console).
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

import { loadCharacter } from "./character.js";
import { Crowd } from "./crowd.js";
import { FollowCamera } from "./follow_camera.js";
import { worldVertices } from "./script.js";
import { CharacterMesh, characterGeometry, Stage } from "./render.js";
import { showError } from "./ui.js";
import { wireHandlers } from "./handlers.js";
import { animate } from "./animate.js";
import { installApi, placeholderApi } from "./api.js";

const MAX_COUNT = 1000;
const PANEL_MARGIN = 10; // CSS pixels between the panel and the canvas' right edge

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

/** The page's URL options, all checked before the page is built; `fps` is the assets' output
 *  rate rule {min, max, default}. */
function readOptions(search, fps) {
  const params = new URLSearchParams(search);
  return {
    count: intParam(params, "count", 1, 1, MAX_COUNT),
    fps: fpsParam(params, fps),
    shadows: intParam(params, "shadows", 1, 0, 1) === 1,
  };
}

/** The app state: the character and its ui rules, the page's options, the stage, the crowd
 *  (the lead, index 0, is the one the panel drives and the camera follows) and its meshes,
 *  the follow camera, the playback switches, the path being clicked, the circle being
 *  walked and the timing counters. handlers.js adds the panel and the steering controls. */
function init(character, options) {
  const { count, shadows } = options;
  const crowd = new Crowd(character, { count, fps: options.fps });
  const first = worldVertices(character, crowd.frames[0]);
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
  const offsets = crowd.placeOn(size);
  const meshes = offsets.map((o) => new CharacterMesh(stage, character, geometry, o));
  if (count > 1) stage.zoom(Math.min(Math.sqrt(count) * 0.6, 8)); // frame the crowd
  meshes.forEach((m, i) => m.show(crowd.frames[i]));
  return {
    character,
    ui: character.ui,
    options,
    size,
    stage,
    crowd,
    meshes,
    camera: new FollowCamera(stage, character.ui.camera, size),
    panel: null, // handlers.js
    controls: null, // handlers.js
    gl: stage.glName(),
    playing: true,
    speed: 1.0,
    follow: true,
    drawing: false,
    pathPoints: [], // ground points clicked so far
    circle: null, // {centre, radius} while walking in circles
    frozen: false, // api.show(i): a still of one script frame, nothing moves
    timing: {
      stepMs: 0, showMs: 0, steps: 0, shows: 0, // since the last readout
      readout: { fps: 0, updateMicros: 0, stepMicros: 0, showMicros: 0 },
      lastReadout: performance.now(),
      drawn: 0, // frames drawn
      shown: [], // when the recent frames were drawn (ms)
    },
  };
}

const { api, resolveReady, rejectReady } = placeholderApi();
window.dynsurf = api;

async function main() {
  const character = await loadCharacter("character/");
  const options = readOptions(window.location.search, character.ui.fps);
  const app = init(character, options);
  wireHandlers(app);
  app.camera.start(app.crowd.leadPlace());
  installApi(api, app);
  animate(app);
  const motions = character.motions;
  resolveReady({ motions: [...motions], count: options.count, gl: app.gl,
    decoder: character.decoder.kind });
}

main().catch((e) => {
  // the page shows the message alone; the stack (for a developer) goes to the console
  showError(e instanceof AddressError ? e.message : `${e && e.message ? e.message : e}`);
  console.error(e);
  rejectReady(e);
});
