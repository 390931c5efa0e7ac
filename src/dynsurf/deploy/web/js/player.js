// The Player (a faithful port of dynsurf.synth.player.Player): a state machine that turns a
// character into a stream of frames. Internally it runs at the capture rate, one key per
// captured frame step (a latent, the root placement that goes with it, labels); output frames
// at any rate interpolate latents and placement between consecutive keys. With no request the
// current motion plays on through its loop forever; a request routes through the graph's
// next-hop table and plays the transition's blend frames. Latents are float32 (Float32Array /
// Math.fround, like NumPy's float32 arithmetic), roots and angles float64, in the Python
// operation order, so frames equal the Python Player's. Each frame records the captured frames
// it mixes (LATENT_MIX, = PlayerFrame.mix_nodes/mix_weights): the skin decoder blends their
// bones like the Python codec's decode_mix (blend.js mixBones), not the lerped latent.

import { LATENT_MIX, LATENT_YAWS, lerpLatent, planEdge } from "./blend.js";
import { MotionGraph } from "./graph.js";
import { PathFollower, Polyline } from "./path_follow.js";
import { RootState, upIndex, wrapAngle } from "./root_motion.js";
import { FamilySteer } from "./steer.js";

// steering: fraction of the heading error corrected per captured frame, and max turn rate
const STEER_GAIN = 0.15;
const MAX_TURN_RAD_PER_S = 120.0 * (Math.PI / 180.0);
// a motion "travels" (can follow a path) above this speed, in character sizes per second
const MIN_TRAVEL = 0.05;

/** [n0, wa * w0, ...a, m0, wb * v0, ...b]: the mix of (wa * latent a + wb * latent b). */
function scaledMix(a, wa, b, wb) {
  const out = new Array(a.length + b.length);
  for (let i = 0; i < a.length; i += 2) {
    out[i] = a[i];
    out[i + 1] = wa * a[i + 1];
  }
  for (let i = 0, o = a.length; i < b.length; i += 2, o += 2) {
    out[o] = b[i];
    out[o + 1] = wb * b[i + 1];
  }
  return out;
}

/** A bad request (unknown motion, node out of range, a motion that cannot follow a path). */
export class PlayerError extends Error {
  constructor(message) {
    super(message);
    this.name = "PlayerError";
  }
}

export class Player {
  constructor(character, { fps = null, motion = null, headingCorrection = true } = {}) {
    this.character = character;
    this.graph = new MotionGraph(character);
    // as Python: null/undefined (or the capture rate itself) is the capture rate; another is
    // an output rate in the assets' range (dynsurf.values.OUTPUT_FPS, the CLI's --fps): 0 is
    // not "the default", NaN would stop the clock and Infinity (or a string) would make a
    // script of unbounded length
    const { min, max } = character.ui.fps;
    if (fps === null || fps === undefined || fps === +character.fps) {
      this.fps = +character.fps;
    } else if (typeof fps === "number" && Number.isFinite(fps) && fps >= min && fps <= max) {
      this.fps = fps;
    } else {
      throw new PlayerError(`player fps must be between ${min} and ${max}, got ${fps}`);
    }
    this.sourceFps = +character.fps;
    this.upAxis = character.upAxis;
    this._up = upIndex(this.upAxis);
    this.headingCorrection = headingCorrection;
    this._motions = [...character.motions];
    this._offsets = Object.assign(Object.create(null), character.offsets);
    this._d = character.latentDim;
    this._z = character.latents;
    const total = character.totalFrames;
    const roots = character.roots;
    // per-node velocity inside its own motion (frame 0 copies frame 1's)
    this._vel = new Float64Array(total * 3);
    this._height = new Float64Array(total);
    for (const m of this._motions) {
      const a = this._offsets[m], n = character.frames[m];
      for (let i = 1; i < n; i++) {
        for (let c = 0; c < 3; c++) {
          this._vel[3 * (a + i) + c] = roots[3 * (a + i) + c] - roots[3 * (a + i - 1) + c];
        }
      }
      if (n > 1) for (let c = 0; c < 3; c++) this._vel[3 * a + c] = this._vel[3 * (a + 1) + c];
    }
    for (let i = 0; i < total; i++) this._height[i] = roots[3 * i + this._up];
    this._heading = Object.create(null);
    this._travel = Object.create(null);
    for (const m of this._motions) {
      this._heading[m] = character.motionInfo[m].heading;
      this._travel[m] = character.motionInfo[m].travel;
    }
    this._size = character.size;
    this._stay = this._stayEdges();
    this._blendMotions = null;
    // motion families (families.js); steering blends their members (docs/steering.md)
    this._families = [...(character.families || [])];
    this._initialMotion = motion || this._motions[0];
    this._checkMotion(this._initialMotion);
    this.reset();
  }

  // ------------------------------------------------------------------ public API
  get motions() {
    return [...this._motions];
  }

  get node() {
    return this._node;
  }

  get currentMotion() {
    return this._motionOf(this._node);
  }

  get blending() {
    return this._queue.length > 0;
  }

  get requestedMotion() {
    return this._target;
  }

  get position() {
    return Array.from(this._root.position);
  }

  get framesInMotion() {
    return this._inMotion;
  }

  get pathDone() {
    return this._follower !== null && this._follower.done;
  }

  get following() {
    return this._follower !== null && !this._follower.done;
  }

  /** Mean horizontal root speed of a motion, units per second. */
  speed(motion) {
    return this._travel[motion] / Math.max(1, this.character.frames[motion] - 1) * this.sourceFps;
  }

  /** Expected time to cover the path being followed at its motion's speed. */
  pathSeconds() {
    if (this._follower === null) return null;
    const m = this._followMotion || this.currentMotion;
    return this._follower.path.length / Math.max(this.speed(m), 1e-9);
  }

  /** Back to the first frame of `motion` (default: the initial one) at the origin. */
  reset(motion = null) {
    motion = motion || this._initialMotion;
    this._checkMotion(motion);
    this._node = this._offsets[motion];
    this._root = new RootState(this.upAxis);
    this._root.position[this._up] = this._height[this._node];
    this._queue = [];
    this._target = null;
    this._targetNode = null;
    this._inMotion = 0;
    this._follower = null;
    this._followMotion = null;
    this._actionMotion = null;
    this._frameIndex = 0;
    this._prev = this._makeKey(this._latent(this._node), this._node, "play", 0.0, motion, motion,
      "step");
    this._next = null;
    this._keyTime = 0;
    this._snapshot = null;
    this.transitionsTaken = 0;
    // steering (docs/steering.md): the family state while inside one, the request [speed
    // units/s, world heading radians], the family it targets, leaving / stopping
    this._fam = null;
    this._steerReq = null;
    this._steerFamily = null;
    this._exit = false;
    this._stopping = false;
    /** What a steer request could not do (a speed outside the family's range), each once. */
    this.steerNotes = [];
  }

  /** Go to `motion` through the cheapest transition; it then loops there. */
  request(motion) {
    this._checkMotion(motion);
    this._rewindLookahead();
    this._endSteer(motion);
    this._targetNode = null;
    this._target = motion === this.currentMotion && this._queue.length === 0 ? null : motion;
  }

  /** Go to a graph node: route into its motion, then play on until reaching it. */
  requestFrame(node) {
    if (!(Number.isInteger(node) && node >= 0 && node < this.graph.numNodes)) {
      throw new PlayerError(`node ${node} is not in the graph (0 .. ${this.graph.numNodes - 1})`);
    }
    this._rewindLookahead();
    this._endSteer(this._motionOf(node));
    this._targetNode = node;
    this._target = this._motionOf(node);
  }

  /** Travel along a ground polyline [[x, y], ...] in `motion` (default: the current one),
   *  steering towards it; each [fraction, motion] action is requested once that fraction of
   *  the path is covered, then `motion` resumes. */
  follow(pointsXY, actions = [], { motion = null, lookahead = null } = {}) {
    motion = motion || this.currentMotion;
    this._checkMotion(motion);
    if (!this._travels(motion)) {
      const loco = this._motions.filter((m) => this._travels(m));
      throw new PlayerError(`motion '${motion}' does not travel, so it cannot `
        + `follow a path (travelling motions: ${loco.join(", ") || "none"})`);
    }
    const acts = [];
    for (const [frac, act] of actions) {
      this._checkMotion(act);
      if (!(frac >= 0.0 && frac <= 1.0)) {
        throw new PlayerError(`path action fraction must be in [0, 1], got ${frac}`);
      }
      acts.push({ fraction: +frac, motion: act });
    }
    acts.sort((a, b) => a.fraction - b.fraction);
    const speed = this.speed(motion);
    const path = new Polyline(pointsXY);
    const la = lookahead !== null ? lookahead : Math.max(0.6 * speed, 0.3 * this._size);
    this._endSteer(motion);
    this._follower = new PathFollower(path, la, Math.max(speed / 3, 0.5 * la), acts);
    this._followMotion = motion;
    if (this.currentMotion !== motion) this.request(motion);
  }

  // ------------------------------------------------------------------ steering
  /** The character's motion families (what `steer` blends). */
  get families() {
    return [...this._families];
  }

  /** Whether the newest key comes from a family blend. */
  get steering() {
    return this._fam !== null;
  }

  /** The character's travel heading in the world, degrees counter-clockwise seen from above
   *  (Player.heading): world yaw + the travel direction of what plays. */
  get heading() {
    let theta;
    if (this._fam !== null) {
      theta = this._fam.theta();
    } else {
      const m = this.currentMotion;
      let t = this._travels(m) ? this._heading[m] : null;
      if (t === null && this._families.length) t = this._heading[this._families[0].reference];
      theta = t || 0.0;
    }
    return wrapAngle(this._root.yaw + theta) * (180.0 / Math.PI);
  }

  /** Travel at `speed` (units/s) towards world `heading` (degrees, as `heading`): a family's
   *  members blended for the speed, reached through the graph (docs/steering.md). Speed 0 is
   *  stop(); a speed outside the family's range is clamped (noted once in steerNotes). */
  steer(speed, heading) {
    speed = +speed;
    heading = +heading;
    if (!(Number.isFinite(speed) && Number.isFinite(heading)) || speed < 0) {
      throw new PlayerError(`steer needs a finite speed >= 0 and a finite heading, got speed `
        + `${speed}, heading ${heading}`);
    }
    if (!this._families.length) {
      throw new PlayerError("this character has no motion family, so it cannot be steered "
        + "(declare one with `dynsurf graph ... --family NAME=motion1,motion2`)");
    }
    this._rewindLookahead();
    this._follower = null;
    this._followMotion = this._actionMotion = null;
    if (speed === 0) {
      this._stopNow();
      return;
    }
    this._steerReq = [speed, heading * (Math.PI / 180.0)];
    this._stopping = false;
    this._exit = false;
    if (this._fam !== null) {
      this._target = this._targetNode = null; // a request still leaving is dropped
      this._noteRange(this._fam.family, this._fam.setSpeed(speed));
      return;
    }
    let fam = this._families[0];
    for (const f of this._families) if (rangeDistance(f, speed) < rangeDistance(fam, speed)) fam = f;
    this._steerFamily = fam;
    const [lo, hi] = fam.speedRange;
    this._noteRange(fam, speed < lo ? -1 : (speed > hi ? 1 : 0));
    if (!fam.members.includes(this.currentMotion)) {
      const cands = fam.straight.length ? fam.straight : fam.members;
      let nearest = cands[0];
      for (const m of cands) {
        if (Math.abs(fam.speed(m) - speed) < Math.abs(fam.speed(nearest) - speed)) nearest = m;
      }
      this._targetNode = null;
      this._target = nearest;
    }
  }

  /** Stand still: weights to the slowest member, then the rest motion if there is one. */
  stop() {
    this._rewindLookahead();
    this._follower = null;
    this._followMotion = this._actionMotion = null;
    this._stopNow();
  }

  /** The motion stop() ends in (computed by the Python Player, shipped in the assets). */
  restMotion() {
    return this.character.restMotion ?? null;
  }

  _stopNow() {
    if (this._fam !== null) {
      this._stopping = true;
      this._exit = false;
      this._target = this._targetNode = null;
      this._fam.setMember(this._fam.slowest);
      return;
    }
    this._steerReq = null;
    const rest = this.restMotion();
    if (rest !== null && this._travels(this.currentMotion)) {
      this._targetNode = null;
      this._target = rest;
    }
  }

  _noteRange(fam, side) {
    if (side === 0) return;
    const [lo, hi] = fam.speedRange;
    const msg = `steer: speed clamped to family '${fam.name}''s range ${g3(lo)} .. ${g3(hi)} `
      + `units/s (${side < 0 ? "below" : "above"} it)`;
    if (!this.steerNotes.includes(msg)) this.steerNotes.push(msg);
  }

  _endSteer(motion = null) {
    this._steerReq = null;
    this._stopping = false;
    if (this._fam !== null) {
      const fam = this._fam.family;
      this._exit = true;
      this._fam.setMember(fam.members.includes(motion) ? fam.index(motion)
        : this._fam.dominantStraight);
    }
  }

  _enterFamily() {
    const fam = this._steerFamily, req = this._steerReq;
    if (fam === null || req === null || this._queue.length) return false;
    const m = this.currentMotion;
    if (!fam.members.includes(m)) return false;
    const headings = Object.create(null);
    for (const k of this._motions) headings[k] = this._heading[k] ?? 0.0;
    const fs = new FamilySteer(fam, this._offsets, this._vel, this._height, headings,
      this.sourceFps, this.upAxis);
    const local = this._node - this._offsets[m];
    if (!fs.inCycle(m, local)) return false;
    // a turning member's frames are turned back inside the family: the world yaw takes over
    this._root.turn(fs.start(m, local));
    this._noteRange(fam, fs.setSpeed(req[0]));
    this._fam = fs;
    this._target = this._targetNode = null;
    return true;
  }

  /** The next key from the family state, or null once it has handed over to the graph. */
  _familyKey() {
    const fs = this._fam;
    if (this._exit && fs.settledOn(argmaxOf(fs.target))) {
      this._root.turn(-fs.exitYaw()); // the member plays on in capture coordinates
      this._fam = null;
      this._exit = false;
      this._inMotion = 0;
      return null;
    }
    if (this._stopping && fs.settledOn(fs.slowest)) {
      const rest = this.restMotion();
      if (rest !== null) {
        this._fam = null;
        this._stopping = false;
        this._inMotion = 0;
        this._target = rest;
        this._targetNode = null;
        this._steerReq = null;
        return null;
      }
    }
    if (this._steerReq !== null) {
      const err = wrapAngle(this._steerReq[1] - (this._root.yaw + fs.theta()));
      const limit = MAX_TURN_RAD_PER_S / this.sourceFps;
      const dyaw = Math.min(Math.max(STEER_GAIN * err, -limit), limit);
      // the turn rate asked of the turning members (deg/s); the yaw turns by dyaw in all
      if (!(this._stopping || this._exit)) fs.setTurn(dyaw * (180.0 / Math.PI) * this.sourceFps);
      this._root.turn(dyaw);
    }
    const k = fs.key();
    this._root.advance(k.velocity, k.height);
    this._node = k.node;
    const d = this._d;
    const z = new Float64Array(d);
    for (let q = 0; q < k.mix.length; q += 2) {
      const row = this._latent(k.mix[q]), w = k.mix[q + 1];
      for (let c = 0; c < d; c++) z[c] += w * row[c];
    }
    const key = this._makeKey(z, k.node, "play", 0.0, k.member, k.member, "step", null, k.mix);
    key.family = fs.family.name;
    key.yaws = k.yaws.some((y) => y !== 0) ? k.yaws : null;
    return key;
  }

  /** Advance one output frame. */
  step() {
    const t = this._frameIndex / this.fps;
    const tau = this._frameIndex * this.sourceFps / this.fps; // captured-clock position
    this._frameIndex += 1;
    while (tau >= this._keyTime + 1 - 1e-9) this._advanceKey();
    const frac = tau - this._keyTime;
    const a = this._prev;
    let z, pos, yaw, label, weight, mix, yaws = null;
    if (frac <= 1e-9) {
      z = a.z;
      mix = a.mix;
      yaws = a.yaws ?? null;
      pos = a.position;
      yaw = a.yaw;
      label = a;
      weight = a.weight;
    } else {
      if (this._next === null) this._next = this._generateKey();
      const b = this._next;
      z = lerpLatent(a.z, b.z, frac);
      mix = scaledMix(a.mix, 1.0 - frac, b.mix, frac);
      if (a.yaws || b.yaws) {
        yaws = [...(a.yaws ?? new Array(a.mix.length / 2).fill(0.0)),
          ...(b.yaws ?? new Array(b.mix.length / 2).fill(0.0))];
      }
      pos = [0, 1, 2].map((i) => (1.0 - frac) * a.position[i] + frac * b.position[i]);
      yaw = a.yaw + frac * wrapAngle(b.yaw - a.yaw);
      label = frac < 0.5 ? a : b;
      const wa = a.state === "blend" && b.state === "blend" ? a.weight : 0.0;
      weight = b.state === "blend" ? (1.0 - frac) * wa + frac * b.weight : label.weight;
      if (label.state !== "blend") weight = 0.0; // a play frame has no blend weight
    }
    const latent = Float32Array.from(z);
    LATENT_MIX.set(latent, mix);
    if (yaws !== null) LATENT_YAWS.set(latent, yaws);
    return {
      motion: label.state === "blend" ? label.targetMotion : label.sourceMotion,
      state: label.state,
      blendWeight: weight,
      sourceMotion: label.sourceMotion,
      targetMotion: label.targetMotion,
      node: label.node,
      time: t,
      latent,
      position: Array.from(pos),
      yaw,
      edgeKind: label.edgeKind,
      sourceNode: label.sourceNode,
      family: label.family,
    };
  }

  // ------------------------------------------------------------------ internals
  _latent(node) {
    return this._z.subarray(node * this._d, (node + 1) * this._d);
  }

  _travels(motion) {
    return this._heading[motion] !== null && this.speed(motion) >= MIN_TRAVEL * this._size;
  }

  _checkMotion(motion) {
    if (!this._motions.includes(motion)) {
      throw new PlayerError(`unknown motion '${motion}' (valid: `
        + `${this._motions.join(", ")})`);
    }
  }

  _motionOf(node) {
    return this.graph.motionOf(node);
  }

  _makeKey(z, node, state, weight, src, tgt, kind, sourceNode = null, mix = null) {
    return {
      z: Float32Array.from(z), node, state, weight, sourceMotion: src, targetMotion: tgt,
      position: Float64Array.from(this._root.position), yaw: this._root.yaw, edgeKind: kind,
      sourceNode: sourceNode === null ? node : sourceNode, mix: mix || [node, 1.0],
      family: "", yaws: null,
    };
  }

  _advanceKey() {
    if (this._next === null) this._next = this._generateKey();
    this._prev = this._next;
    this._next = null;
    this._keyTime += 1;
  }

  _headingOffset(edge) {
    return this.headingCorrection ? edge.yaw : 0.0;
  }

  /** For motions whose default continuation leaves them, the in-motion blend edge that keeps
   *  them playing (the latest reachable by steps before the exit). */
  _stayEdges() {
    const out = new Map();
    const g = this.character.graph;
    for (const m of this._motions) {
      const first = this._offsets[m];
      const last = first + this.character.frames[m] - 1;
      let n = first, exit = null;
      while (n <= last) {
        const e = this.graph.nextFrame(n);
        if (e.kind !== "step") {
          exit = e;
          break;
        }
        n = e.dst;
      }
      if (exit === null || this._motionOf(exit.dst) === m) continue;
      const exitNode = exit.src;
      let best = -1;
      for (let e = 0; e < g.edges; e++) {
        const s = g.src[e], d = g.dst[e];
        if (g.kind[e] !== 0 && s >= first && s <= exitNode && d >= first && d <= last
            && d < s + 1) {
          // max by (src, -cost): the first of equal keys wins, as Python's max
          if (best < 0 || s > g.src[best] || (s === g.src[best] && -g.cost[e] > -g.cost[best])) {
            best = e;
          }
        }
      }
      if (best >= 0) out.set(g.src[best], this.graph.edge(best));
    }
    return out;
  }

  _chooseEdge() {
    const n = this._node;
    const here = this._motionOf(n);
    if (this._target !== null && here === this._target && this._queue.length === 0
        && (this._targetNode === null || this._targetNode === n)) {
      this._target = null;
      this._targetNode = null;
    }
    if (this._target !== null && here !== this._target) {
      try {
        return this.graph.nextEdge(n, this._target);
      } catch (e) {
        if (e.name !== "UnreachableError") throw e; // not reachable: play on, still pending
      }
    }
    if (this._target === null && this._stay.has(n)) return this._stay.get(n);
    return this.graph.nextFrame(n);
  }

  _queueBlend(edge) {
    const plan = planEdge(this.graph, edge);
    const delta = this._headingOffset(edge);
    let wPrev = 0.0;
    const srcM = this._motionOf(edge.src);
    const L = plan.weight.length;
    // blend frame 0 (a = 0) is the source frame already shown, except for a one-frame edge
    for (let t = L > 1 ? 1 : 0; t < L; t++) {
      const a = plan.weight[t];
      const s = plan.source[t], g = plan.target[t];
      const vel = [0, 1, 2].map((c) => (1.0 - a) * this._vel[3 * s + c] + a * this._vel[3 * g + c]);
      this._queue.push({
        z: lerpLatent(this._latent(s), this._latent(g), a),
        velocity: vel,
        height: (1.0 - a) * this._height[s] + a * this._height[g],
        dyaw: (a - wPrev) * delta,
        source: s, target: g, weight: a, kind: edge.kind, mix: [s, 1.0 - a, g, a],
      });
      wPrev = a;
    }
    this._blendMotions = [srcM, this._motionOf(edge.dst)];
    this.transitionsTaken += 1;
  }

  /** Follow mode: turn towards the path and fire its actions (outside blends). */
  _steer() {
    const f = this._follower;
    if (f === null || f.done) return;
    const [desired, fired] = f.update(this._root.groundXY());
    for (const act of fired) {
      this._actionMotion = act;
      this.request(act);
    }
    if (this._queue.length) return;
    const theta = this._heading[this.currentMotion];
    if (theta === null) return;
    const err = wrapAngle(desired - (this._root.yaw + theta));
    const limit = MAX_TURN_RAD_PER_S / this.sourceFps;
    this._root.turn(Math.min(Math.max(STEER_GAIN * err, -limit), limit));
  }

  _actionFinished() {
    const m = this._actionMotion;
    if (m === null || this.currentMotion !== m || this._queue.length) return false;
    const last = this._offsets[m] + this.character.frames[m] - 1;
    return this._node >= last || this._inMotion >= this.character.frames[m] - 1;
  }

  /** Forget a key generated ahead only as the interpolation partner of the frames shown so
   *  far, so a request shapes the very next output frame (not while following a path). */
  _rewindLookahead() {
    if (this._next === null || this._snapshot === null || this._follower !== null) return;
    const [node, root, queue, inMotion, blendMotions, taken, fam, target, flags] = this._snapshot;
    this._node = node;
    this._root = root;
    this._queue = queue;
    this._inMotion = inMotion;
    this._blendMotions = blendMotions;
    this.transitionsTaken = taken;
    this._fam = fam !== null ? fam.copy() : null;
    [this._target, this._targetNode] = target;
    [this._exit, this._stopping, this._steerReq] = flags;
    this._next = null;
  }

  _generateKey() {
    this._snapshot = [this._node, this._root.copy(), [...this._queue], this._inMotion,
      this._blendMotions, this.transitionsTaken, this._fam !== null ? this._fam.copy() : null,
      [this._target, this._targetNode], [this._exit, this._stopping, this._steerReq]];
    if (this._fam !== null) {
      const key = this._familyKey();
      if (key !== null) return key;
    }
    if (this._fam === null && this._steerReq !== null && this._enterFamily()) {
      const key = this._familyKey();
      if (key !== null) return key;
    }
    if (this._follower !== null) {
      this._steer();
      if (this._actionFinished()) {
        this._actionMotion = null;
        this.request(this._followMotion || this.currentMotion);
      }
    }
    if (this._queue.length === 0) {
      const edge = this._chooseEdge();
      if (edge.kind === "step") {
        const n = edge.dst;
        this._inMotion += 1;
        this._node = n;
        this._root.advance(this._vel.subarray(3 * n, 3 * n + 3), this._height[n]);
        const m = this._motionOf(n);
        return this._makeKey(this._latent(n), n, "play", 0.0, m, m, "step");
      }
      this._queueBlend(edge);
    }
    const b = this._queue.shift();
    this._root.turn(b.dyaw);
    this._root.advance(b.velocity, b.height);
    this._node = b.target;
    const [srcM, tgtM] = this._blendMotions;
    if (this._queue.length === 0) this._inMotion = 0;
    return this._makeKey(b.z, b.target, "blend", b.weight, srcM, tgtM, b.kind, b.source, b.mix);
  }
}

/** How far `speed` lies outside the family's speed range (0 inside). */
function rangeDistance(family, speed) {
  const [lo, hi] = family.speedRange;
  return Math.max(lo - speed, 0.0, speed - hi);
}

function argmaxOf(a) {
  let best = 0;
  for (let i = 1; i < a.length; i++) if (a[i] > a[best]) best = i;
  return best;
}

/** Python's f"{x:.3g}" for the speeds of a note. */
function g3(x) {
  return String(Number(x.toPrecision(3)));
}
