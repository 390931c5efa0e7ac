// The page's UI rules (the follow camera, "walk in circles", the path motion, the readout
// period, the output rate's range), read from character.json's `ui` object. They are written
// from dynsurf.synth.ui_rules, the module `dynsurf play`'s viewer reads too, so the page copies
// none of them (docs/web.md "UI rules").

const positive = (x) => typeof x === "number" && Number.isFinite(x) && x > 0;
const count = (x) => Number.isInteger(x) && x >= 2;
const fraction = (x) => typeof x === "number" && x > 0 && x <= 1;

/** The rules of a character.json (`manifest.ui`), checked: {camera: {lagS,
 *  velocitySmoothingS, jumpSpeed}, circle: {radius, lapFraction, lapPoints, drawnPoints,
 *  action: {at, motion}}, pathMotion, readoutPeriodS, fps: {min, max, default}}. A file
 *  without them (written before they were shipped) is refused with `Err`, naming `file`. */
export function readUiRules(manifest, file, Err) {
  const ui = manifest.ui;
  if (ui === undefined || ui === null) {
    throw new Err(`${file}: no "ui" rules (the follow camera, circles, path motion and fps `
      + "range the page takes from the assets); rewrite the site with dynsurf web");
  }
  const bad = (what) => new Err(`${file}: malformed "ui" rules: ${what}`);
  const { camera, circle, fps } = ui;
  if (!(positive(camera?.lag_s) && positive(camera?.velocity_smoothing_s)
        && positive(camera?.jump_speed))) {
    throw bad("camera needs positive lag_s, velocity_smoothing_s and jump_speed");
  }
  const action = circle?.action;
  if (!(positive(circle?.radius) && fraction(circle?.lap_fraction) && count(circle?.lap_points)
        && count(circle?.drawn_points) && fraction(action?.at)
        && typeof action?.motion === "string")) {
    throw bad("circle needs a positive radius, lap_fraction in (0, 1], lap_points and "
      + "drawn_points of at least 2 and an action {at in (0, 1], motion}");
  }
  if (typeof ui.path_motion !== "string" || !positive(ui.readout_period_s)) {
    throw bad("path_motion must be a motion name and readout_period_s positive");
  }
  if (!(Number.isInteger(fps?.min) && fps.min >= 1 && positive(fps?.max) && fps.max >= fps.min
        && Number.isInteger(fps?.default) && fps.default >= fps.min && fps.default <= fps.max)) {
    throw bad("fps needs whole min >= 1 and default, min <= default <= max");
  }
  return {
    camera: { lagS: camera.lag_s, velocitySmoothingS: camera.velocity_smoothing_s,
      jumpSpeed: camera.jump_speed },
    circle: { radius: circle.radius, lapFraction: circle.lap_fraction,
      lapPoints: circle.lap_points, drawnPoints: circle.drawn_points,
      action: { at: action.at, motion: action.motion } },
    pathMotion: ui.path_motion,
    readoutPeriodS: ui.readout_period_s,
    fps: { min: fps.min, max: fps.max, default: fps.default },
  };
}

/** The motion a path is walked in (ui_rules.path_motion): the rule's if the character has
 *  it, else `current`. */
export function pathMotion(rules, motions, current) {
  return motions.includes(rules.pathMotion) ? rules.pathMotion : current;
}

/** One lap's [[fraction, motion]] actions (ui_rules.lap_actions): the rule's if the character
 *  has its motion, else none. */
export function lapActions(rules, motions) {
  const { at, motion } = rules.circle.action;
  return motions.includes(motion) ? [[at, motion]] : [];
}
