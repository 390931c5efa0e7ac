// Steering inside a motion family (a faithful port of dynsurf.synth.steer, docs/steering.md):
// the member weights move towards the ones chosen for the requested speed at a bounded rate
// (WEIGHT_SECONDS for the full range: no pop), the shared phase advances one blended frame per
// captured-rate key, every member with weight contributes its two captured frames at that
// phase, and the root moves by the members' captured velocities scaled by the rate each is
// played at. Turning members are blended over (speed, turn rate): their frames and velocities
// are turned back by the heading they have reached, and the yaw they advance goes to the
// Player's world yaw. Float64 throughout, in the Python operation order, so keys equal the
// Python ones.

import { TURN_MEMBER_DEG_S, memberYaw, pyMod } from "./families.js";
import { toGround, yawMatrix } from "./root_motion.js";

/** The member weights cross their full range (one-hot to one-hot) in at least this long. */
export const WEIGHT_SECONDS = 0.5;
/** Turn-rate requests below this (deg / s) blend no turning member (synth/steer). */
export const TURN_DEADBAND_DEG_S = 2.0;
/** A turning member may take weight with its speed this fraction off the request's. */
export const SPEED_SLACK = 0.02;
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

/** [weights (k,), side] for a requested `speed` (units/s) and turn rate `turn` (deg/s,
 *  counter-clockwise +): the 2-D parametric blend of synth/steer.parametric_weights. */
export function parametricWeights(speeds, turns, lengths, speed, turn) {
  const k = speeds.length;
  const straight = [];
  for (let i = 0; i < k; i++) if (Math.abs(turns[i]) < TURN_MEMBER_DEG_S) straight.push(i);
  const ss = straight.map((i) => speeds[i]);
  const [ws, side] = speedWeights(ss, straight.map((i) => lengths[i]), speed);
  const w = new Float64Array(k);
  straight.forEach((i, j) => { w[i] = ws[j]; });
  const mag = Math.max(0.0, Math.abs(turn) - TURN_DEADBAND_DEG_S);
  const r = turn < 0 || Object.is(turn, -0) ? -mag : mag; // math.copysign
  const cand = [];
  for (let i = 0; i < k; i++) {
    if (Math.abs(turns[i]) >= TURN_MEMBER_DEG_S && turns[i] * r > 0) cand.push(i);
  }
  if (r === 0.0 || !cand.length) return [w, side];
  const lo = ss[0], hi = ss[ss.length - 1];
  const v = Math.min(Math.max(speed, lo), hi);
  let c = cand[0];
  for (const i of cand) if (Math.abs(speeds[i] - v) < Math.abs(speeds[c] - v)) c = i;
  const sc = speeds[c];
  let uc = Math.min(1.0, r / turns[c]);
  const tol = SPEED_SLACK * v;
  if (sc > lo) uc = Math.min(uc, (v - lo + tol) / (sc - lo));
  if (sc < hi) uc = Math.min(uc, (hi - v + tol) / (hi - sc));
  const u = new Float64Array(k);
  u[c] = uc;
  if (uc < 1.0) {
    const rest = Math.min(Math.max((v - uc * sc) / (1.0 - uc), lo), hi);
    let j = -1; // searchsorted(ss, rest, side="right") - 1
    while (j + 1 < ss.length && ss[j + 1] <= rest) j++;
    if (ss.length === 1 || j >= ss.length - 1) {
      u[straight[straight.length - 1]] += 1.0 - uc;
    } else {
      const a = (rest - ss[j]) / (ss[j + 1] - ss[j]);
      u[straight[j]] += (1.0 - uc) * (1.0 - a);
      u[straight[j + 1]] += (1.0 - uc) * a;
    }
  }
  let sum = 0.0;
  for (let i = 0; i < k; i++) {
    w[i] = u[i] / lengths[i];
    sum += w[i];
  }
  for (let i = 0; i < k; i++) w[i] /= sum;
  return [w, side];
}

/** Row-major 3x3 `R` (9) times the 3-vector at `v[o..o+2]`. */
function matVec(R, v, o) {
  const out = [0.0, 0.0, 0.0];
  for (let i = 0; i < 3; i++) {
    out[i] = R[3 * i] * v[o] + R[3 * i + 1] * v[o + 1] + R[3 * i + 2] * v[o + 2];
  }
  return out;
}

/** Blending state of one family (synth/steer.FamilySteer). `offsets` motion -> first node,
 *  `velocities` Float64Array (nodes * 3) and `heights` (nodes,) the Player's per-node root
 *  velocity and height, `headings` motion -> captured travel heading (radians). */
export class FamilySteer {
  constructor(family, offsets, velocities, heights, headings, fps, upAxis = "y") {
    this.family = family;
    this.fps = fps;
    this.upAxis = upAxis;
    this._off = family.members.map((m) => offsets[m]);
    this._vel = velocities;
    this._height = heights;
    this._theta = family.members.map((m) => headings[m] ?? 0.0);
    this.lengths = family.cycles.map(([s, e]) => e - s);
    this.speeds = [...family.speeds];
    this.turns = [...family.turns];
    this.turning = this.turns.map((t) => Math.abs(t) >= TURN_MEMBER_DEG_S);
    const firstStraight = this.turning.indexOf(false);
    this.slowest = firstStraight >= 0 ? firstStraight : 0;
    this._anyTurning = this.turning.includes(true);
    this.rate = 1.0 / (WEIGHT_SECONDS * fps);
    const k = family.members.length;
    this.phi = 0.0;
    this.w = new Float64Array(k);
    this.target = new Float64Array(k);
    this.speedReq = 0.0;
    this.turnReq = 0.0;
    for (let i = 0; i < k; i++) if (this.turning[i]) this._theta[i] = this._turnedHeading(i);
  }

  copy() {
    const out = Object.create(FamilySteer.prototype);
    Object.assign(out, this);
    out.w = Float64Array.from(this.w);
    out.target = Float64Array.from(this.target);
    return out;
  }

  /** Heading (radians) member `index` has reached at local `frame` (memberYaw). */
  yawAt(index, frame) {
    return memberYaw(this.turns[index], frame, this.family.cycles[index][0], this.fps);
  }

  /** A turning member's travel heading with its velocities turned back (capture coords). */
  _turnedHeading(index) {
    const [s, e] = this.family.cycles[index];
    const d = [0.0, 0.0, 0.0];
    for (let f = s; f < e; f++) {
      const v = matVec(yawMatrix(-this.yawAt(index, f), this.upAxis), this._vel,
        3 * (this._off[index] + f));
      for (let c = 0; c < 3; c++) d[c] += v[c];
    }
    const g = toGround(d, this.upAxis);
    return Math.atan2(g[1], g[0]);
  }

  /** Whether local `frame` of `member` lies in its loop cycle (where the state can start). */
  inCycle(member, frame) {
    const [s, e] = this.family.cycles[this.family.index(member)];
    return s <= frame && frame < e;
  }

  /** Begin at `member`'s local `frame`: its phase, all weight on it. Returns the heading
   *  (radians) the member has reached there, for the world yaw to take over. */
  start(member, frame) {
    const i = this.family.index(member);
    this.phi = this.family.phaseAt(member, frame);
    this.w = new Float64Array(this.w.length);
    this.w[i] = 1.0;
    this.target = Float64Array.from(this.w);
    const [s, e] = this.family.cycles[i];
    return this.yawAt(i, s + pyMod(frame - s, e - s));
  }

  /** Target weights for `speed` (and the last turn rate); -1 / 0 / +1: below / inside /
   *  above the range. */
  setSpeed(speed) {
    this.speedReq = speed;
    if (!this._anyTurning) {
      const [w, side] = speedWeights(this.speeds, this.lengths, speed);
      this.target = w;
      return side;
    }
    const [w, side] = parametricWeights(this.speeds, this.turns, this.lengths, this.speedReq,
      this.turnReq);
    this.target = w;
    return side;
  }

  /** Target weights for the last speed and turn rate `turn` (deg/s); no-op without turning
   *  members. */
  setTurn(turn) {
    if (!this._anyTurning) return;
    this.turnReq = turn;
    this.target = parametricWeights(this.speeds, this.turns, this.lengths, this.speedReq,
      this.turnReq)[0];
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
    const w = Array.from(this.w, (x, i) => (this.turning[i] ? -1.0 : x));
    const best = argmax(w);
    return w[best] > 0 ? best : this.slowest;
  }

  /** Heading (radians) the dominant member has reached at its frame a (Python exit_yaw). */
  exitYaw() {
    const d = this.dominant;
    return this.yawAt(d, this.family.frameAt(this.family.members[d], this.phi)[0]);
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

  /** Advance one captured-rate key (docs/steering.md steps 1-5): {mix, yaws, velocity,
   *  height, member, node, turn}; mix is flat [node, weight, ...] (weights summing to one),
   *  yaws one per mix entry (radians its frame is turned by). */
  key() {
    this.w = moveWeights(this.w, this.target, this.rate);
    // the phase step that advances the members' frames by one on (weighted) average
    const here = this.frames();
    let sum = 0;
    for (const [i, , , , rate] of here) sum += this.w[i] * rate;
    const dphi = 1.0 / sum;
    const before = new Map(here.map(([i, a, , t]) => [i, a + t]));
    this.phi = pyMod(this.phi + dphi, 1.0);
    const mix = [], yaws = [];
    const vel = [0.0, 0.0, 0.0];
    let turn = 0.0;
    for (const [i, a, b, t] of this.frames()) {
      const wi = this.w[i];
      const na = this._off[i] + a, nb = this._off[i] + b;
      mix.push(na, wi * (1.0 - t));
      const ya = -this.yawAt(i, a), yb = -this.yawAt(i, b);
      yaws.push(ya);
      if (t > 0) {
        mix.push(nb, wi * t);
        yaws.push(yb);
      }
      // member i's captured displacement over the frames it actually advanced
      const adv = pyMod(a + t - before.get(i), this.lengths[i]);
      const f = wi * adv;
      if (this.turning[i]) {
        const va = matVec(yawMatrix(ya, this.upAxis), this._vel, 3 * na);
        const vb = matVec(yawMatrix(yb, this.upAxis), this._vel, 3 * nb);
        for (let c = 0; c < 3; c++) vel[c] += f * ((1.0 - t) * va[c] + t * vb[c]);
        turn += f * (this.turns[i] * (Math.PI / 180.0)) / this.fps;
      } else {
        for (let c = 0; c < 3; c++) {
          vel[c] += f * ((1.0 - t) * this._vel[3 * na + c] + t * this._vel[3 * nb + c]);
        }
      }
    }
    let height = 0.0;
    for (let q = 0; q < mix.length; q += 2) height += mix[q + 1] * this._height[mix[q]];
    const d = this.dominant;
    const member = this.family.members[d];
    const a = this.family.frameAt(member, this.phi)[0];
    return { mix, yaws, velocity: vel, height, member, node: this._off[d] + a, turn };
  }
}

function argmax(a) {
  let best = 0;
  for (let i = 1; i < a.length; i++) if (a[i] > a[best]) best = i;
  return best;
}
