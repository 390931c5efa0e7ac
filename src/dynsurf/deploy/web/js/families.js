// Motion families (a port of dynsurf.graph.families.Family, docs/steering.md): members of one
// kind (walk, run) with their loop cycles, DTW phase maps, speeds and turn rates, read from
// character.json `families` + the payload's `family_phase`, checked like the Python loader
// (families_from_json): a malformed record is one CharacterError naming the file.

/** A member turning faster than this (deg / s, either way) is a turning member. */
export const TURN_MEMBER_DEG_S = 10.0;

/** Heading (radians) a turning member has reached at (fractional) local `frame` of its cycle
 *  starting at `start` (graph/families.member_yaw): 0 for a straight member. */
export function memberYaw(turnDegS, frame, start, fps) {
  if (Math.abs(turnDegS) < TURN_MEMBER_DEG_S) return 0.0;
  return turnDegS * (Math.PI / 180.0) * (frame - start) / fps;
}

/** A family record: the Python Family's fields and its frameAt / phaseAt. */
export class Family {
  constructor(name, members, reference, cycles, phases, speeds, turns) {
    this.name = name;
    this.members = members; // [k] motion names, slowest first
    this.reference = reference;
    this.cycles = cycles; // [k] [start, end) local frames
    this.phases = phases; // [k] Float64Array (L_m,), strictly increasing, span < 1
    this.speeds = speeds; // [k] units / s
    this.turns = turns; // [k] deg / s
  }

  index(member) {
    const i = this.members.indexOf(member);
    if (i < 0) throw new Error(`motion '${member}' is not in family '${this.name}'`);
    return i;
  }

  speed(member) {
    return this.speeds[this.index(member)];
  }

  /** Whether `member` is a turning member (|turn| >= TURN_MEMBER_DEG_S). */
  turning(member) {
    return Math.abs(this.turns[this.index(member)]) >= TURN_MEMBER_DEG_S;
  }

  /** The members that do not turn (|turn| < TURN_MEMBER_DEG_S), slowest first. */
  get straight() {
    return this.members.filter((m, i) => Math.abs(this.turns[i]) < TURN_MEMBER_DEG_S);
  }

  /** [slowest, fastest] straight member speed, units / s (Family.speed_range). */
  get speedRange() {
    let sp = this.speeds.filter((s, i) => Math.abs(this.turns[i]) < TURN_MEMBER_DEG_S);
    if (!sp.length) sp = this.speeds;
    return [Math.min(...sp), Math.max(...sp)];
  }

  /** [frameA, frameB, t]: the member's local captured frames at phase phi (mod 1) and the
   *  fraction between them (Family.frame_at). */
  frameAt(member, phi) {
    const i = this.index(member);
    const [start, end] = this.cycles[i];
    const p = this.phases[i];
    const L = end - start;
    let u = pyMod(phi, 1.0);
    if (u < p[0]) u += 1.0;
    // searchsorted(p, u, side="right") - 1: the last j with p[j] <= u
    let lo = 0, hi = L;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (p[mid] <= u) lo = mid + 1;
      else hi = mid;
    }
    const j = Math.min(Math.max(lo - 1, 0), L - 1);
    const nxt = j + 1 < L ? p[j + 1] : p[0] + 1.0;
    let t = (u - p[j]) / (nxt - p[j]);
    t = Math.min(Math.max(t, 0.0), 1.0 - 2 ** -53);
    return [start + j, start + ((j + 1) % L), t];
  }

  /** Phase in [0, 1) of the member's local frame (Family.phase_at). */
  phaseAt(member, frame) {
    const i = this.index(member);
    const [start, end] = this.cycles[i];
    return pyMod(this.phases[i][pyMod(frame - start, end - start)], 1.0);
  }
}

/** Python's % (the result takes the divisor's sign). */
export function pyMod(a, b) {
  const r = a % b;
  return r !== 0 && (r < 0) !== (b < 0) ? r + b : r;
}

/** The families of a character.json (`manifest.families`, [] when absent) with the phases of
 *  `phase` (Float64Array (P,) or null), checked against the motions' frame counts. */
export function readFamilies(manifest, phase, frames, file, Err) {
  const docs = manifest.families ?? [];
  const bad = (what) => new Err(`${file}: malformed families: ${what}`);
  if (!Array.isArray(docs)) throw bad("not a list");
  if (docs.length && !phase) throw bad("no family_phase array in the payload");
  const out = [];
  const seen = new Set();
  let o = 0;
  for (const d of docs) {
    const name = d?.name, ms = d?.members;
    if (typeof name !== "string" || seen.has(name)) throw bad(`bad or repeated name ${name}`);
    seen.add(name);
    if (!Array.isArray(ms) || ms.length < 2) throw bad(`family '${name}' has fewer than two members`);
    const members = ms.map((m) => m?.motion);
    if (new Set(members).size !== members.length) throw bad(`family '${name}' lists a motion twice`);
    if (!members.includes(d.reference)) throw bad(`family '${name}': reference is not a member`);
    const cycles = [], phases = [], speeds = [], turns = [];
    for (const m of ms) {
      const mo = m.motion;
      if (!(typeof mo === "string" && mo in frames)) throw bad(`family '${name}': no motion '${mo}'`);
      const [s, e] = Array.isArray(m.cycle) ? m.cycle : [NaN, NaN];
      if (!(Number.isInteger(s) && Number.isInteger(e) && s >= 0 && s < e - 1 && e - 1 < frames[mo])) {
        throw bad(`family '${name}': cycle of '${mo}' is outside its ${frames[mo]} frames`);
      }
      const p = phase.subarray(o, o + e - s);
      o += e - s;
      let ok = p.length === e - s && p[0] >= 0 && p[0] < 1 && p[p.length - 1] < p[0] + 1;
      for (let i = 0; ok && i < p.length; i++) ok = Number.isFinite(p[i]) && (i === 0 || p[i] > p[i - 1]);
      if (!ok) {
        throw bad(`family '${name}': phases of '${mo}' are not strictly increasing over less `
          + "than one cycle from [0, 1)");
      }
      if (!(Number.isFinite(m.speed) && Number.isFinite(m.turn))) throw bad(`family '${name}': bad speed or turn`);
      cycles.push([s, e]);
      phases.push(p);
      speeds.push(+m.speed);
      turns.push(+m.turn);
    }
    for (let i = 1; i < speeds.length; i++) {
      if (speeds[i] < speeds[i - 1]) throw bad(`family '${name}': members are not sorted by speed`);
    }
    out.push(new Family(name, members, d.reference, cycles, phases, speeds, turns));
  }
  if (phase && o !== phase.length) throw bad(`family_phase holds ${phase.length} values, the cycles ${o}`);
  const rest = manifest.rest_motion ?? null;
  if (rest !== null && !(typeof rest === "string" && rest in frames)) throw bad(`unknown rest_motion '${rest}'`);
  return { families: out, restMotion: rest };
}
