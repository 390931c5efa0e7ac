// Root motion (port of dynsurf.synth.root_motion): the world placement of the character is a
// rotation about the up axis (yaw) plus a translation; captured root velocities are turned by
// the yaw and integrated, heights are taken absolutely. Float64 throughout, like NumPy.

const AXIS = { x: 0, y: 1, z: 2 };
// horizontal axes (h1, h2) with h1 x h2 = up, so positive yaw turns h1 towards h2
const HORIZONTAL = { y: [0, 2, -1.0], z: [0, 1, 1.0], x: [1, 2, 1.0] };

export function upIndex(upAxis) {
  if (!(upAxis in AXIS)) throw new Error(`up axis must be x, y or z, got ${upAxis}`);
  return AXIS[upAxis];
}

/** World unit vectors [h1, h2, up]: ground coordinates (a, b) mean a*h1 + b*h2. */
export function groundBasis(upAxis) {
  const [i1, i2, sign] = HORIZONTAL[upAxis];
  const h1 = [0, 0, 0], h2 = [0, 0, 0], up = [0, 0, 0];
  h1[i1] = 1.0;
  h2[i2] = sign;
  up[upIndex(upAxis)] = 1.0;
  return [h1, h2, up];
}

function dot3(p, h) {
  return p[0] * h[0] + p[1] * h[1] + p[2] * h[2];
}

/** A world point [x, y, z] -> its ground-plane coordinates [a, b]. */
export function toGround(p, upAxis) {
  const [h1, h2] = groundBasis(upAxis);
  return [dot3(p, h1), dot3(p, h2)];
}

/** Ground coordinates [a, b] (+ height on the up axis) -> a world point. */
export function fromGround(xy, upAxis, height = 0.0) {
  const [h1, h2, up] = groundBasis(upAxis);
  return [0, 1, 2].map((i) => xy[0] * h1[i] + xy[1] * h2[i] + height * up[i]);
}

/** Row-major 3x3 rotation (9 numbers) by `angle` about the up axis (h1 turns towards h2). */
export function yawMatrix(angle, upAxis) {
  const [h1, h2, up] = groundBasis(upAxis);
  const c = Math.cos(angle), s = Math.sin(angle);
  const R = new Array(9);
  for (let i = 0; i < 3; i++) {
    for (let j = 0; j < 3; j++) {
      R[3 * i + j] = up[i] * up[j] + c * (h1[i] * h1[j] + h2[i] * h2[j])
        + s * (h2[i] * h1[j] - h1[i] * h2[j]);
    }
  }
  return R;
}

/** Angle in (-pi, pi]. */
export function wrapAngle(a) {
  return Math.atan2(Math.sin(a), Math.cos(a));
}

/** Heading angle of a clip's overall horizontal travel (roots: flat [x,y,z,...]), or null. */
export function travelHeading(roots, start, count, upAxis, minDistance = 0.0) {
  const a = toGround(roots.slice(3 * start, 3 * start + 3), upAxis);
  const last = start + count - 1;
  const b = toGround(roots.slice(3 * last, 3 * last + 3), upAxis);
  const d0 = b[0] - a[0], d1 = b[1] - a[1];
  if (Math.hypot(d0, d1) <= minDistance) return null;
  return Math.atan2(d1, d0);
}

/** Where the character is: yaw about the up axis and a position (float64). */
export class RootState {
  constructor(upAxis, position = null, yaw = 0.0) {
    this.upAxis = upAxis;
    this.up = upIndex(upAxis);
    this.position = position ? Float64Array.from(position) : new Float64Array(3);
    this.yaw = +yaw;
    this.rot = yawMatrix(this.yaw, upAxis);
  }

  copy() {
    const c = Object.create(RootState.prototype);
    c.upAxis = this.upAxis;
    c.up = this.up;
    c.position = Float64Array.from(this.position);
    c.yaw = this.yaw;
    c.rot = this.rot.slice(); // = yawMatrix(yaw): the same numbers, not recomputed
    return c;
  }

  turn(delta) {
    if (delta !== 0) {
      this.yaw = wrapAngle(this.yaw + delta);
      this.rot = yawMatrix(this.yaw, this.upAxis);
    }
  }

  /** Move by a captured per-frame velocity turned by the yaw; the up coordinate := height. */
  advance(velocity, height, fraction = 1.0) {
    const v = [velocity[0], velocity[1], velocity[2]];
    v[this.up] = 0.0;
    const R = this.rot, p = this.position;
    for (let i = 0; i < 3; i++) {
      p[i] = p[i] + fraction * (R[3 * i] * v[0] + R[3 * i + 1] * v[1] + R[3 * i + 2] * v[2]);
    }
    p[this.up] = height;
  }

  groundXY() {
    return toGround(this.position, this.upAxis);
  }
}

/** Centred vertices (N*3) placed in the world by `yaw` and `position` (float32 like Python). */
export function place(centred, position, yaw, upAxis, out = new Float32Array(centred.length)) {
  const R = yawMatrix(yaw, upAxis).map(Math.fround);
  const px = Math.fround(position[0]), py = Math.fround(position[1]);
  const pz = Math.fround(position[2]);
  for (let i = 0; i < centred.length; i += 3) {
    const x = centred[i], y = centred[i + 1], z = centred[i + 2];
    out[i] = x * R[0] + y * R[1] + z * R[2] + px;
    out[i + 1] = x * R[3] + y * R[4] + z * R[5] + py;
    out[i + 2] = x * R[6] + y * R[7] + z * R[8] + pz;
  }
  return out;
}
