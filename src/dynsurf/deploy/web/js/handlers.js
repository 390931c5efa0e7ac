// The page's handlers: what the panel's controls (ui.js), the steering keys and stick
// (controls.js) and clicks on the ground do to the app state (app.js `init`). Walking in
// circles and the path motion follow the assets' ui rules (ui_rules.js), as the viewer does.

import * as THREE from "three";
import { groundBasis } from "./render.js";
import { Panel } from "./ui.js";
import { SteerControls } from "./controls.js";
import { lapActions, pathMotion } from "./ui_rules.js";

/** Points [[x, y], ...] of a counter-clockwise arc (viewer_scene.circle_arc). */
export function circleArc(centre, radius, start, sweep, points) {
  const out = [];
  for (let i = 0; i < points; i++) {
    const a = start + (sweep * i) / (points - 1);
    out.push([centre[0] + radius * Math.cos(a), centre[1] + radius * Math.sin(a)]);
  }
  return out;
}

/** The motion the lead walks paths in (the rules' path motion, else its current one). */
function leadPathMotion(app) {
  return pathMotion(app.ui, app.character.motions, app.crowd.lead.currentMotion);
}

/** The next lap of the circle from where the lead is: the rules' fraction of the circle
 *  (a path that ends where it starts would be done at once), with the lap's actions. */
export function nextLap(app) {
  const { circle } = app;
  const rule = app.ui.circle;
  const here = app.crowd.leadGround();
  const start = Math.atan2(here[1] - circle.centre[1], here[0] - circle.centre[0]);
  const arc = circleArc(circle.centre, circle.radius, start, rule.lapFraction * 2 * Math.PI,
    rule.lapPoints);
  app.crowd.lead.follow(arc, lapActions(app.ui, app.character.motions),
    { motion: leadPathMotion(app) });
}

export function stopCircling(app) {
  if (app.circle === null) return;
  app.circle = null;
  app.panel.setCircling(false);
  app.stage.drawPath([]);
}

/** Start walking in circles (true), or stop if already circling (false). */
function toggleCircling(app) {
  if (app.circle !== null) {
    stopCircling(app);
    return false;
  }
  const start = app.crowd.leadGround();
  const rule = app.ui.circle;
  const radius = rule.radius * app.size;
  app.circle = { centre: [start[0] - radius, start[1]], radius };
  try {
    nextLap(app);
  } catch (e) {
    app.circle = null;
    throw e;
  }
  app.stage.drawPath(circleArc(app.circle.centre, radius, 0, 2 * Math.PI, rule.drawnPoints));
  return true;
}

/** The panel's actions (ui.js Panel): each may throw, which the panel shows. */
function panelActions(app) {
  const { crowd, stage } = app;
  return {
    motion: (m) => { stopCircling(app); app.controls.release(); crowd.lead.request(m); },
    togglePlay: () => { app.playing = !app.playing; return app.playing; },
    reset: () => {
      stopCircling(app);
      crowd.reset();
      app.pathPoints = [];
      stage.drawPath([]);
    },
    speed: (v) => { app.speed = v; },
    follow: (on) => { app.follow = on; },
    // while points are being clicked the camera holds still, so each lands (and stays)
    // under the pointer; following resumes when drawing stops
    drawing: (on) => { app.drawing = on; },
    followPath: () => {
      if (!app.pathPoints.length) throw new Error("click the ground to add points first");
      stopCircling(app);
      const pts = [crowd.leadGround(), ...app.pathPoints];
      app.controls.release();
      crowd.lead.follow(pts, [], { motion: leadPathMotion(app) });
      stage.drawPath(pts);
      app.pathPoints = [];
    },
    clearPath: () => { app.pathPoints = []; stage.drawPath([]); },
    circle: () => toggleCircling(app),
    count: (n) => {
      const q = new URLSearchParams(window.location.search);
      q.set("count", String(n));
      window.location.search = q.toString();
    },
  };
}

/** The camera's forward heading on the ground (degrees, counter-clockwise seen from above):
 *  steering is relative to it. */
export function viewHeading(app) {
  const { stage } = app;
  const d = new THREE.Vector3().subVectors(stage.controls.target, stage.camera.position)
    .applyMatrix4(stage.fromYUp);
  const [h1, h2] = groundBasis(app.character.upAxis);
  const a = d.x * h1[0] + d.y * h1[1] + d.z * h1[2], b = d.x * h2[0] + d.y * h2[1] + d.z * h2[2];
  return Math.atan2(b, a) * (180 / Math.PI);
}

/** Path drawing: a click (not a drag that orbits) on the ground adds a waypoint. */
function wirePathDrawing(app) {
  const canvas = app.stage.renderer.domElement;
  let down = null;
  canvas.addEventListener("pointerdown", (e) => { down = [e.clientX, e.clientY]; });
  canvas.addEventListener("pointerup", (e) => {
    if (!app.drawing || !down || Math.hypot(e.clientX - down[0], e.clientY - down[1]) > 5) return;
    const hit = app.stage.groundHit(e.clientX, e.clientY);
    if (hit) {
      app.pathPoints.push(hit);
      app.stage.drawPath(app.pathPoints);
    }
  });
}

/** Wire every input to `app`: the panel (app.panel), the steering controls (app.controls,
 *  WASD / arrows / gamepad, relative to the camera's view) and path drawing. */
export function wireHandlers(app) {
  app.panel = new Panel(app.character, panelActions(app), { count: app.options.count });
  app.controls = new SteerControls(app.crowd.lead, {
    viewHeading: () => viewHeading(app), message: (t) => app.panel.message(t) });
  wirePathDrawing(app);
}
