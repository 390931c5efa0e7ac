// The follow camera: the port of dynsurf.synth.ui_rules.FollowCamera (the rule `dynsurf play`'s
// viewer follows too), with its constants from the assets' ui rules (ui_rules.js). Each frame
// the view's centre eases (time constant camera.lagS) towards where the lead will be one time
// constant from now: its ground velocity, smoothed, times the lag. An eased camera aimed at the
// lead itself trails it by speed x lag (a runner, 2 m behind, ended up under the panel).

import * as THREE from "three";

export class FollowCamera {
  /** `stage`: render.js's Stage; `rules`: the ui rules' camera {lagS, velocitySmoothingS,
   *  jumpSpeed}; `size`: the character's size (data units, for the jump speed). */
  constructor(stage, rules, size) {
    this.stage = stage;
    this.rules = rules;
    this.size = size;
    this.target = new THREE.Vector3(); // the lead in three.js coordinates
    this.velocity = new THREE.Vector3(); // its ground velocity (x, z per second), smoothed
    this.last = new THREE.Vector3();
    this.step = new THREE.Vector3();
    this.delta = new THREE.Vector3();
    this.focus = new THREE.Vector3();
  }

  /** Pan the view at once so it is centred on `place` ([x, y, z], data coordinates). */
  centreOn(place) {
    const { stage, target } = this;
    stage.toWorld(place, target);
    stage.pan(this.delta.set(target.x - stage.controls.target.x, 0,
      target.z - stage.controls.target.z));
  }

  /** The first view: centred on the lead at `place`, which is where the velocity starts. */
  start(place) {
    this.centreOn(place);
    this.last.copy(this.target);
    this.stage.setFocus(this.target);
  }

  /** One frame `dt` seconds on with the lead at `place`: the velocity estimate always, the
   *  view's centre only when `following` (a user's own view is left alone otherwise). */
  update(place, dt, following) {
    const { stage, target, velocity, step, rules } = this;
    stage.toWorld(place, target);
    if (dt > 0) {
      step.subVectors(target, this.last).divideScalar(dt).setY(0);
      // a jump (reset, a new path's start) is no velocity
      if (step.length() > rules.jumpSpeed * this.size) step.set(0, 0, 0);
      velocity.lerp(step, 1 - Math.exp(-dt / rules.velocitySmoothingS));
    }
    this.last.copy(target);
    if (following) {
      const lag = rules.lagS;
      const a = 1 - Math.exp(-dt / lag);
      const aimX = target.x + velocity.x * lag, aimZ = target.z + velocity.z * lag;
      this.delta.set((aimX - stage.controls.target.x) * a, 0, (aimZ - stage.controls.target.z) * a);
      stage.pan(this.delta);
    }
    this.focus.set(stage.controls.target.x, 0, stage.controls.target.z);
    stage.setFocus(this.focus);
  }
}
