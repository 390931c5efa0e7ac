// Steering inside a motion family (a faithful port of dynsurf.synth.steer, docs/steering.md):
// the member weights move towards the ones chosen for the requested speed at a bounded rate
// (WEIGHT_SECONDS for the full range: no pop), the shared phase advances one blended frame per
// captured-rate key, every member with weight contributes its two captured frames at that
// phase, and the root moves by the members' captured velocities scaled by the rate each is
// played at. Float64 throughout, in the Python operation order, so keys equal the Python ones.

import { TURN_MEMBER_DEG_S, pyMod } from "./families.js";

/** The member weights cross their full range (one-hot to one-hot) in at least this long. */
export const WEIGHT_SECONDS = 0.5;
export { TURN_MEMBER_DEG_S };

/** [weights (k,), side]: the weights whose blend travels at `speed` and -1 / 0 / +1 for a
 *  request below / inside / above the range (clamped), as synth/steer.speed_weights. */
export function speedWeights(speeds, lengths, speed) {
  const k = speeds.length;
  const side = speed < speeds[0] ? -1 : (speed > speeds[k - 1] ? 1 : 0);
  const v = Math.min(Math.max(speed, speeds[0]), speeds[k - 1]);
  const w = new Float64Array(k);
  let j = -1; // searchsorted(s, v, side="right") - 1
  while (j + 1 < k && speeds[j + 1] <= v) j++;
  if (j >= k - 1) {
    w[k - 1] = 1.0;
    return [w, side];
  }
  const lo = lengths[j] * (v - speeds[j]), hi = lengths[j + 1] * (speeds[j + 1] - v);
  const a = lo + hi > 0 ? lo / (lo + hi) : 0.0;
  w[j] = 1.0 - a;
  w[j + 1] = a;
  return [w, side];
}

/** `w` (k,) moved towards `target` (k,) along the straight line, no component by more than
 *  `rate` (synth/steer.move_weights). */
export function moveWeights(w, target, rate) {
  let big = 0.0;
  const d = new Float64Array(w.length);
  for (let i = 0; i < w.length; i++) {
    d[i] = target[i] - w[i];
    big = Math.max(big, Math.abs(d[i]));
  }
  if (big <= rate) return Float64Array.from(target);
  const out = new Float64Array(w.length);
  const f = rate / big;
  for (let i = 0; i < w.length; i++) out[i] = w[i] + d[i] * f;
  return out;
}

/** Blending state of one family (synth/steer.FamilySteer). `offsets` motion -> first node,
 *  `velocities` Float64Array (nodes * 3) and `heights` (nodes,) the Player's per-node root
 *  velocity and height, `headings` motion -> captured travel heading (radians). */
export class FamilySteer {
  constructor(family, offsets, velocities, heights, headings, fps) {
    this.family = family;
    this._off = family.members.map((m) => offsets[m]);
    this._vel = velocities;
    this._height = heights;
    this._theta = family.members.map((m) => headings[m] ?? 0.0);
    this.lengths = family.cycles.map(([s, e]) => e - s);
    this.speeds = [...family.speeds];
    this.rate = 1.0 / (WEIGHT_SECONDS * fps);
    // turning members are not blended here yet (the Python Player turns them back and
    // blends them over speed and turn rate, docs/steering.md): their weight stays 0, the
    // world yaw does all the turning
    this._straight = [];
    family.turns.forEach((t, i) => { if (Math.abs(t) < TURN_MEMBER_DEG_S) this._straight.push(i); });
    if (!this._straight.length) this._straight = family.members.map((m, i) => i);
    this.slowest = this._straight[0];
    const k = family.members.length;
    this.phi = 0.0;
    this.w = new Float64Array(k);
    this.target = new Float64Array(k);
  }

  copy() {
    const out = Object.create(FamilySteer.prototype);
    Object.assign(out, this);
    out.w = Float64Array.from(this.w);
    out.target = Float64Array.from(this.target);
    return out;
  }

  /** Whether local `frame` of `member` lies in its loop cycle (where the state can start). */
  inCycle(member, frame) {
    const [s, e] = this.family.cycles[this.family.index(member)];
    return s <= frame && frame < e;
  }

  /** Begin at `member`'s local `frame`: its phase, all weight on it. */
  start(member, frame) {
    const i = this.family.index(member);
    this.phi = this.family.phaseAt(member, frame);
    this.w = new Float64Array(this.w.length);
    this.w[i] = 1.0;
    this.target = Float64Array.from(this.w);
  }

  /** Target weights for `speed`; returns -1 / 0 / +1: below / inside / above the range. */
  setSpeed(speed) {
    const st = this._straight;
    const [ws, side] = speedWeights(st.map((i) => this.speeds[i]), st.map((i) => this.lengths[i]),
      speed);
    const w = new Float64Array(this.w.length);
    st.forEach((i, j) => { w[i] = ws[j]; });
    this.target = w;
    return side;
  }

  /** Target all weight on member `index` (leaving, stopping). */
  setMember(index) {
    this.target = new Float64Array(this.w.length);
    this.target[index] = 1.0;
  }

  /** The member with the largest weight (the first on a tie, as np.argmax). */
  get dominant() {
    return argmax(this.w);
  }

  /** The straight member with the largest weight (the slowest if none has). */
  get dominantStraight() {
    let best = -1;
    for (const i of this._straight) if (best < 0 || this.w[i] > this.w[best]) best = i;
    return this.w[best] > 0 ? best : this.slowest;
  }

  settledOn(index) {
    return this.w[index] >= 1.0 - 1e-12;
  }

  /** Travel heading of the blend in capture coordinates (radians): the members' headings'
   *  circular mean weighted by `w`. */
  theta() {
    let s = 0.0, c = 0.0;
    for (let i = 0; i < this.w.length; i++) {
      s += this.w[i] * Math.sin(this._theta[i]);
      c += this.w[i] * Math.cos(this._theta[i]);
    }
    return Math.atan2(s, c);
  }

  /** [member index, frame a, frame b, t, frames per unit phase there] of every member with
   *  weight, at the phase. */
  frames() {
    const out = [];
    this.family.members.forEach((m, i) => {
      if (this.w[i] > 0) {
        const [a, b, t] = this.family.frameAt(m, this.phi);
        const p = this.family.phases[i];
        const j = a - this.family.cycles[i][0];
        const gap = j + 1 < p.length ? p[j + 1] - p[j] : p[0] + 1.0 - p[p.length - 1];
        out.push([i, a, b, t, 1.0 / gap]);
      }
    });
    return out;
  }

  /** Advance one captured-rate key (docs/steering.md steps 1-5): {mix, velocity, height,
   *  member, node}; mix is flat [node, weight, ...] (weights summing to one). */
  key() {
    this.w = moveWeights(this.w, this.target, this.rate);
    // the phase step that advances the members' frames by one on (weighted) average
    const here = this.frames();
    let sum = 0;
    for (const [i, , , , rate] of here) sum += this.w[i] * rate;
    const dphi = 1.0 / sum;
    const before = new Map(here.map(([i, a, , t]) => [i, a + t]));
    this.phi = pyMod(this.phi + dphi, 1.0);
    const mix = [];
    const vel = [0.0, 0.0, 0.0];
    for (const [i, a, b, t] of this.frames()) {
      const wi = this.w[i];
      const na = this._off[i] + a, nb = this._off[i] + b;
      mix.push(na, wi * (1.0 - t));
      if (t > 0) mix.push(nb, wi * t);
      // member i's captured displacement over the frames it actually advanced
      const adv = pyMod(a + t - before.get(i), this.lengths[i]);
      const f = wi * adv;
      for (let c = 0; c < 3; c++) {
        vel[c] += f * ((1.0 - t) * this._vel[3 * na + c] + t * this._vel[3 * nb + c]);
      }
    }
    let height = 0.0;
    for (let q = 0; q < mix.length; q += 2) height += mix[q + 1] * this._height[mix[q]];
    const d = this.dominant;
    const member = this.family.members[d];
    const a = this.family.frameAt(member, this.phi)[0];
    return { mix, velocity: vel, height, member, node: this._off[d] + a };
  }
}

function argmax(a) {
  let best = 0;
  for (let i = 1; i < a.length; i++) if (a[i] > a[best]) best = i;
  return best;
}
