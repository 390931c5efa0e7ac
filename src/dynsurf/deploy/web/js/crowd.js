// The page's characters (?count=N): one Player each, the lead (index 0) the one the panel
// drives and the camera follows, the others changing motion now and then on a seeded clock;
// every member's place on the ground is its player's root plus its offset in the crowd, and
// the members are kept apart.

import { UnreachableError } from "./graph.js";
import { Player } from "./player.js";
import { groundBasis } from "./render.js";

const CROWD_CHANGE_S = [3, 8]; // crowd members pick a new motion this often (seconds)
const CROWD_GAP = 0.5; // crowd members keep at least this far apart, in character heights

/** A small seeded generator: a crowd looks the same on every load (mulberry32). */
export function rng(seed) {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

/** Crowd offsets [[x, y, z], ...] (count of them) in data coordinates: a square grid on the
 *  ground, `spacing` apart, centred on the lead (index 0, the cell nearest the middle), the
 *  others in order of distance from it. */
export function crowdOffsets(count, upAxis, spacing) {
  const [h1, h2] = groundBasis(upAxis);
  const side = Math.ceil(Math.sqrt(count));
  const cells = [];
  for (let i = 0; i < side * side; i++) {
    cells.push([(i % side) - (side - 1) / 2, Math.floor(i / side) - (side - 1) / 2]);
  }
  cells.sort((p, q) => (p[0] ** 2 + p[1] ** 2) - (q[0] ** 2 + q[1] ** 2)
    || p[1] - q[1] || p[0] - q[0]);
  const lead = cells[0];
  return cells.slice(0, count).map(([a, b]) => [0, 1, 2].map(
    (k) => ((a - lead[0]) * h1[k] + (b - lead[1]) * h2[k]) * spacing));
}

/** Push crowd members apart so no two stand closer than `gap` (ground units): each close
 *  pair moves apart along the line between them, half each (the lead, index 0, the panel's
 *  character, does not move: the other takes all of it). A grid of `gap`-sized cells finds
 *  the pairs, so a frame costs O(count). `ground` [[a, b], ...] is updated in place; the
 *  returned moves [[da, db], ...] are what each member's offset must add. */
export function separate(ground, gap, passes = 3) {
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

export class Crowd {
  /** `count` players of `character` at `fps` output frames per second, member i starting in
   *  motion i (mod the motions), the others at a random moment of it. */
  constructor(character, { count, fps }) {
    const motions = character.motions;
    this.character = character;
    this.count = count;
    this.fps = fps;
    this.random = rng(12345);
    this.players = [];
    this.frames = []; // the frame each member shows
    for (let i = 0; i < count; i++) {
      const p = new Player(character, { fps });
      const m = motions[i % motions.length];
      p.reset(m);
      let f = p.step();
      // crowd members start at different moments of their motion
      const skip = i === 0 ? 0 : Math.floor(this.random() * character.frames[m]);
      for (let s = 0; s < skip; s++) f = p.step();
      this.players.push(p);
      this.frames.push(f);
    }
    this.lead = this.players[0];
    [this.h1, this.h2] = groundBasis(character.upAxis);
  }

  /** Lay the crowd out for a character `size` (data units) tall: the grid's spacing, the gap
   *  kept and the motion clocks. Returns the offsets [[x, y, z], ...]. */
  placeOn(size) {
    this.size = size;
    this.gap = CROWD_GAP * size;
    this.offsets = crowdOffsets(this.count, this.character.upAxis, 1.0 * size);
    this.nextChange = this.players.map(() => this._changeIn());
    return this.offsets;
  }

  _changeIn() {
    return CROWD_CHANGE_S[0] + this.random() * (CROWD_CHANGE_S[1] - CROWD_CHANGE_S[0]);
  }

  /** Data point p [x, y, z] -> ground [a, b]. */
  toGround(p) {
    const { h1, h2 } = this;
    return [p[0] * h1[0] + p[1] * h1[1] + p[2] * h1[2], p[0] * h2[0] + p[1] * h2[1] + p[2] * h2[2]];
  }

  /** Ground [a, b] -> data point [x, y, z] (on the ground plane through the origin). */
  fromGround([a, b]) {
    return [0, 1, 2].map((k) => a * this.h1[k] + b * this.h2[k]);
  }

  /** The lead's ground position [a, b] (its player's root). */
  leadGround() {
    return this.toGround(this.frames[0].position);
  }

  /** Every member's ground position [[a, b], ...] (its player's root plus its offset). */
  positions() {
    return this.frames.map((f, c) => this.toGround([0, 1, 2].map(
      (k) => f.position[k] + this.offsets[c][k])));
  }

  /** The lead's place in data coordinates [x, y, z] (its root plus its offset). */
  leadPlace() {
    return [0, 1, 2].map((k) => this.frames[0].position[k] + this.offsets[0][k]);
  }

  /** Every player to its start (member i in motion i). */
  reset() {
    const motions = this.character.motions;
    this.players.forEach((p, i) => p.reset(motions[i % motions.length]));
  }

  /** `n` player steps of every member (the others change motion when their clock runs out),
   *  then the members pushed apart. */
  step(n) {
    const motions = this.character.motions;
    for (let c = 0; c < this.count; c++) {
      const p = this.players[c];
      if (c > 0) {
        this.nextChange[c] -= n / this.fps;
        if (this.nextChange[c] <= 0) {
          this.nextChange[c] = this._changeIn();
          const m = motions[Math.floor(this.random() * motions.length)];
          try {
            p.request(m);
          } catch (e) { // a motion this member cannot reach from here: it keeps going
            if (!(e instanceof UnreachableError)) throw e;
          }
        }
      }
      let f = this.frames[c];
      for (let s = 0; s < n; s++) f = p.step();
      this.frames[c] = f;
    }
    this.keepApart();
  }

  keepApart() {
    if (this.count < 2) return;
    const moves = separate(this.positions(), this.gap);
    moves.forEach(([da, db], c) => {
      if (da === 0 && db === 0) return;
      for (let k = 0; k < 3; k++) this.offsets[c][k] += da * this.h1[k] + db * this.h2[k];
    });
  }
}
