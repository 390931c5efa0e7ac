// The page's animation: every display frame (requestAnimationFrame) the players owe
// speed x fps x dt output frames; each character steps that many and shows the last, the
// follow camera moves, and every readout period the fps readout and a finished lap of the
// circle are seen to. Works on the app state of app.js `init`.

import * as THREE from "three";
import { frameColour } from "./render.js";
import { nextLap, stopCircling } from "./handlers.js";

const message = (e) => (e && e.message ? e.message : String(e));

/** One output frame (n player steps, the last one shown) for every character, timed: per
 *  character and output frame, step (Player.step) and show (bones + upload). */
export function update(app, n) {
  const t = app.timing;
  const t0 = performance.now();
  app.crowd.step(n);
  const t1 = performance.now();
  for (let c = 0; c < app.crowd.count; c++) app.meshes[c].show(app.crowd.frames[c]);
  const t2 = performance.now();
  t.stepMs += t1 - t0;
  t.steps += n * app.crowd.count;
  t.showMs += t2 - t1;
  t.shows += app.crowd.count;
}

/** Every readout period: the next lap when one is done, and the fps readout. */
function readout(app) {
  const t = app.timing;
  const { lead, count } = app.crowd;
  if (app.circle !== null && app.playing && lead.following === false) {
    try {
      nextLap(app);
    } catch (e) {
      stopCircling(app);
      app.panel.message(message(e));
    }
  }
  const shown = t.shown;
  const span = shown.length >= 2 ? (shown[shown.length - 1] - shown[0]) / 1000 : 0;
  const fps = shown.length >= 2 ? (shown.length - 1) / span : 0;
  const stepMicros = t.steps ? (1000 * t.stepMs) / t.steps : 0;
  const showMicros = t.shows ? (1000 * t.showMs) / t.shows : 0;
  t.readout = { fps, updateMicros: stepMicros + showMicros, stepMicros, showMicros };
  t.stepMs = t.showMs = 0;
  t.steps = t.shows = 0;
  app.panel.fps(`page: ${fps.toFixed(1)} fps · update ${t.readout.updateMicros.toFixed(1)} µs`
    + `/character · ${count} character${count === 1 ? "" : "s"}`);
}

/** Start the display loop. */
export function animate(app) {
  const t = app.timing;
  const colour = new THREE.Color();
  let owed = 0;
  let last = performance.now();
  const tick = (now) => {
    requestAnimationFrame(tick);
    if (app.frozen) { // api.show(i): a still of one script frame, nothing moves
      app.stage.render();
      return;
    }
    const dt = Math.min(Math.max((now - last) / 1000, 0), 0.25);
    last = now;
    try {
      app.controls.update();
    } catch (e) {
      app.panel.message(message(e));
    }
    if (app.playing) {
      owed += app.speed * app.options.fps * dt;
      const n = Math.floor(owed);
      owed -= n;
      if (n > 0) {
        try {
          update(app, n);
        } catch (e) { // a broken player must not spin: stop, and say so (as `dynsurf play`)
          app.playing = false;
          app.panel.setPlaying(false);
          app.panel.message(`playback stopped: ${e && e.message ? e.message : e}`);
          console.error(e);
        }
      }
    }
    app.camera.update(app.crowd.leadPlace(), dt, app.follow && !app.drawing);
    app.stage.controls.update();
    app.stage.render();
    t.drawn += 1;
    t.shown.push(now);
    // the last second of frames, or the last five seconds on a slow GL (at least two frames)
    const shown = t.shown;
    while (shown.length > 2 && shown[0] < now - (shown.length > 30 ? 1000 : 5000)) shown.shift();
    if (now - t.lastReadout > app.ui.readoutPeriodS * 1000) {
      t.lastReadout = now;
      readout(app);
    }
    const frame = app.crowd.frames[0];
    app.panel.status(frame, `#${frameColour(frame, app.character.colors, colour).getHexString()}`,
      app.crowd.lead.following);
  };
  app.stage.render();
  requestAnimationFrame(tick);
}
