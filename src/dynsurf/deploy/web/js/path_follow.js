// Path following (port of dynsurf.synth.path_follow): a ground polyline parametrised by arc
// length, progress along it, a pure-pursuit heading to a look-ahead point, actions fired at
// fractions of the path.

function norm2(x, y) {
  return Math.sqrt(x * x + y * y); // NumPy's norm: sqrt of the sum of squares
}

export class Polyline {
  constructor(points) {
    if (!Array.isArray(points) || points.length < 2
        || !points.every((p) => Array.isArray(p) && p.length === 2)) {
      throw new Error("a path needs at least 2 points [[x, y], ...], got "
        + `${JSON.stringify(points)}`);
    }
    if (!points.every((p) => Number.isFinite(p[0]) && Number.isFinite(p[1]))) {
      throw new Error("path points must be finite numbers");
    }
    const kept = [points[0]];
    for (let i = 1; i < points.length; i++) {
      const a = points[i - 1], b = points[i];
      if (norm2(b[0] - a[0], b[1] - a[1]) > 1e-9) kept.push(b);
    }
    if (kept.length < 2) throw new Error("path has zero length (all points coincide)");
    this.points = kept.map((p) => [+p[0], +p[1]]);
    this.segLen = [];
    this.cum = [0.0];
    for (let i = 1; i < kept.length; i++) {
      const a = this.points[i - 1], b = this.points[i];
      const l = norm2(b[0] - a[0], b[1] - a[1]);
      this.segLen.push(l);
      this.cum.push(this.cum[i - 1] + l);
    }
  }

  get length() {
    return this.cum[this.cum.length - 1];
  }

  _segment(s) {
    // np.searchsorted(cum, s, "right") - 1, clipped to a segment
    let n = 0;
    while (n < this.cum.length && this.cum[n] <= s) n++;
    return Math.min(Math.max(n - 1, 0), this.segLen.length - 1);
  }

  pointAt(s) {
    s = Math.min(Math.max(s, 0.0), this.length);
    const i = this._segment(s);
    const t = (s - this.cum[i]) / this.segLen[i];
    const a = this.points[i], b = this.points[i + 1];
    return [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
  }

  tangentAt(s) {
    s = Math.min(Math.max(s, 0.0), this.length);
    const i = this._segment(s);
    const a = this.points[i], b = this.points[i + 1];
    return [(b[0] - a[0]) / this.segLen[i], (b[1] - a[1]) / this.segLen[i]];
  }

  /** Arc length of the path point closest to xy, searched within [lo, hi]. */
  project(xy, lo = 0.0, hi = null) {
    hi = hi === null ? this.length : Math.min(hi, this.length);
    lo = Math.max(0.0, Math.min(lo, hi));
    let best = Infinity, bestS = 0.0;
    for (let i = 0; i < this.segLen.length; i++) {
      const a = this.points[i], b = this.points[i + 1];
      const d0 = b[0] - a[0], d1 = b[1] - a[1];
      const l = this.segLen[i];
      let t = ((xy[0] - a[0]) * d0 + (xy[1] - a[1]) * d1) / (l * l);
      t = Math.min(Math.max(t, 0.0), 1.0);
      let s = this.cum[i] + t * l;
      s = Math.min(Math.max(s, lo), hi);
      const p = this.pointAt(s);
      const dist = norm2(p[0] - xy[0], p[1] - xy[1]);
      if (dist < best) {
        best = dist;
        bestS = s;
      }
    }
    return bestS;
  }
}

export class PathFollower {
  constructor(path, lookahead, endTolerance, actions = []) {
    this.path = path;
    this.lookahead = lookahead;
    this.endTolerance = endTolerance;
    this.actions = actions.map((a) => ({ fraction: a.fraction, motion: a.motion, fired: false }));
    this.progress = 0.0;
    this.done = false;
  }

  /** Advance with the character at xy: [desired heading angle, motions fired now]. */
  update(xy) {
    const stepWindow = 4.0 * this.lookahead;
    this.progress = Math.max(this.progress, this.path.project(
      xy, this.progress - 0.5 * this.lookahead, this.progress + stepWindow));
    const fired = [];
    const frac = this.progress / this.path.length;
    for (const a of this.actions) {
      if (!a.fired && frac >= a.fraction) {
        a.fired = true;
        fired.push(a.motion);
      }
    }
    const end = this.path.points[this.path.points.length - 1];
    const left = this.path.length - this.progress;
    if (left <= this.endTolerance || (left <= 3 * this.endTolerance
        && norm2(end[0] - xy[0], end[1] - xy[1]) <= this.endTolerance)) {
      this.done = true;
    }
    const aim = this.path.pointAt(this.progress + this.lookahead);
    let d = [aim[0] - xy[0], aim[1] - xy[1]];
    if (Math.hypot(d[0], d[1]) < 1e-9) d = this.path.tangentAt(this.progress);
    return [Math.atan2(d[1], d[0]), fired];
  }
}
