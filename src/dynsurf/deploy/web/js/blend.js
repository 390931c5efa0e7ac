// Blend frames of a transition or loop edge (port of dynsurf.synth.blend): latents mixed along
// the stored DTW warp with smoothstep weights rising from 0 to 1.

/** How a Player frame's latent was made: latent -> [node0, w0, node1, w1, ...], the latent
 *  being sum_i w_i z[node_i] (before float32 rounding). The skin decoder's bones(z) uses it to
 *  combine cached per-node bones (bones are linear in z) instead of the full d x 12K product. */
export const LATENT_MIX = new WeakMap();
/** A Player frame's latent -> the yaw (radians) of each LATENT_MIX entry, when a turning family
 *  member's frames are turned back (PlayerFrame.mix_yaws): the frame is then the mix of each
 *  group of equal yaw decoded and turned by it (character.js decodeCentred). Absent: all 0. */
export const LATENT_YAWS = new WeakMap();

/** C1 ease 3x^2 - 2x^3 on [0, 1] (same operation order as NumPy). */
export function smoothstep(x) {
  const c = Math.min(Math.max(x, 0.0), 1.0);
  return c * c * (3.0 - 2.0 * c);
}

/** a_t for t = 0 .. length-1: 0 at the first frame, 1 at the last. */
export function blendWeights(length) {
  if (length <= 1) return new Float64Array(Math.max(length, 0)).fill(1.0);
  const out = new Float64Array(length);
  for (let t = 0; t < length; t++) out[t] = smoothstep(t / (length - 1));
  return out;
}

/** {source, target, weight} global frames and weights of one loop/transition edge. */
export function planEdge(graph, edge) {
  const n = edge.cl;
  const source = new Int32Array(n), target = new Int32Array(n);
  const base = edge.dst - edge.bv + 1;
  for (let t = 0; t < n; t++) {
    source[t] = edge.src + graph.warpU[edge.warpStart + t];
    target[t] = base + graph.warpV[edge.warpStart + t];
  }
  return { source, target, weight: blendWeights(n) };
}

/** float32 (1 - a) za + a zb, rounded like NumPy float32 arithmetic with a Python float. */
export function lerpLatent(za, zb, a, out = new Float32Array(za.length)) {
  const wa = Math.fround(1.0 - a), wb = Math.fround(a);
  for (let i = 0; i < out.length; i++) {
    out[i] = Math.fround(wa * za[i]) + Math.fround(wb * zb[i]);
  }
  return out;
}

// ---------------------------------------------------------------- rotation-aware bone mix
// Port of dynsurf.codec.skin.bone_blend (float64, the same steps in the same order): the skin
// decoder's blend of the (at most four) captured frames a Player frame mixes.

/** Rotations below about EPS radians between mixed frames blend their pivots linearly. */
const EPS = 1e-3;

function det3(m, o = 0) {
  return m[o] * (m[o + 4] * m[o + 8] - m[o + 5] * m[o + 7])
    - m[o + 1] * (m[o + 3] * m[o + 8] - m[o + 5] * m[o + 6])
    + m[o + 2] * (m[o + 3] * m[o + 7] - m[o + 4] * m[o + 6]);
}

/** Orthogonal polar factor of a row-major 3x3 (Float64Array(9), det != 0) by the scaled
 *  Newton iteration X <- (g X + X^-T / g) / 2 (det of the result: the sign of det m). */
function orthogonalFactor(m) {
  const X = Float64Array.from(m);
  const Y = new Float64Array(9);
  for (let it = 0; it < 100; it++) {
    const d = det3(X);
    // inverse transpose: the cofactor matrix over the determinant
    Y[0] = (X[4] * X[8] - X[5] * X[7]) / d;
    Y[1] = (X[5] * X[6] - X[3] * X[8]) / d;
    Y[2] = (X[3] * X[7] - X[4] * X[6]) / d;
    Y[3] = (X[2] * X[7] - X[1] * X[8]) / d;
    Y[4] = (X[0] * X[8] - X[2] * X[6]) / d;
    Y[5] = (X[1] * X[6] - X[0] * X[7]) / d;
    Y[6] = (X[1] * X[5] - X[2] * X[4]) / d;
    Y[7] = (X[2] * X[3] - X[0] * X[5]) / d;
    Y[8] = (X[0] * X[4] - X[1] * X[3]) / d;
    let nx = 0, ny = 0;
    for (let i = 0; i < 9; i++) { nx += X[i] * X[i]; ny += Y[i] * Y[i]; }
    const g = it < 8 ? Math.sqrt(Math.sqrt(ny / nx)) : 1.0;
    let change = 0;
    for (let i = 0; i < 9; i++) {
      const v = 0.5 * (g * X[i] + Y[i] / g);
      change += (v - X[i]) * (v - X[i]);
      X[i] = v;
    }
    if (it >= 8 && change <= 1e-30) break;
  }
  return X;
}

/** Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 (row-major). */
function smallestEigenvector(P) {
  const p1 = P[1] * P[1] + P[2] * P[2] + P[5] * P[5];
  let lam;
  const q = (P[0] + P[4] + P[8]) / 3;
  const p2 = (P[0] - q) ** 2 + (P[4] - q) ** 2 + (P[8] - q) ** 2 + 2 * p1;
  const p = Math.sqrt(p2 / 6);
  if (p1 === 0 || p === 0) {
    const diag = [P[0], P[4], P[8]];
    const i = diag.indexOf(Math.min(...diag));
    return [0, 1, 2].map((a) => (a === i ? 1 : 0));
  } else {
    const B = P.map((v, i) => (v - (i % 4 === 0 ? q : 0)) / p);
    const r = Math.min(Math.max(det3(B) / 2, -1), 1);
    lam = q + 2 * p * Math.cos(Math.acos(r) / 3 + (2 * Math.PI) / 3);
  }
  const r0 = [P[0] - lam, P[1], P[2]], r1 = [P[3], P[4] - lam, P[5]];
  const r2 = [P[6], P[7], P[8] - lam];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
    a[0] * b[1] - a[1] * b[0]];
  let best = null, bn = -1;
  for (const c of [cross(r0, r1), cross(r0, r2), cross(r1, r2)]) {
    const n = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
    if (n > bn) { bn = n; best = c; }
  }
  const n = Math.sqrt(bn);
  return best.map((v) => v / n);
}

/** L = R S for a bone's linear part L (row-major 3x3) and its vertex spread `shape`
 *  (bone_blend.rotation_stretch): R the rotation nearest to L shape (Kabsch: the
 *  orthogonal factor, its flattest direction flipped if it reflects), S = R^T L. */
export function rotationStretch(L, shape) {
  const LM = mul3(L, shape);
  let R;
  if (Math.abs(det3(LM)) > 1e-300) {
    R = orthogonalFactor(LM);
    if (det3(R) < 0) {
      const v = smallestEigenvector(mulT3(R, LM));
      const H = new Float64Array(9);
      for (let a = 0; a < 3; a++) {
        for (let b = 0; b < 3; b++) H[a * 3 + b] = (a === b ? 1 : 0) - 2 * v[a] * v[b];
      }
      R = mul3(R, H);
    }
  } else {
    R = new Float64Array([1, 0, 0, 0, 1, 0, 0, 0, 1]);
  }
  return [R, mulT3(R, L)];
}

/** Rotation (row-major 3x3 at offset o) -> unit quaternion [w, x, y, z] (Shepperd). */
export function rotationToQuaternion(R, o = 0) {
  const r00 = R[o], r11 = R[o + 4], r22 = R[o + 8];
  const tr = r00 + r11 + r22;
  const d21 = R[o + 7] - R[o + 5], d02 = R[o + 2] - R[o + 6], d10 = R[o + 3] - R[o + 1];
  const a01 = R[o + 1] + R[o + 3], a02 = R[o + 2] + R[o + 6], a12 = R[o + 5] + R[o + 7];
  let b = 0, m = tr;
  if (r00 > m) { b = 1; m = r00; }
  if (r11 > m) { b = 2; m = r11; }
  if (r22 > m) { b = 3; }
  if (b === 0) {
    const s = 2.0 * Math.sqrt(Math.max(1.0 + tr, 1e-300));
    return [0.25 * s, d21 / s, d02 / s, d10 / s];
  }
  if (b === 1) {
    const s = 2.0 * Math.sqrt(Math.max(1.0 + r00 - r11 - r22, 1e-300));
    return [d21 / s, 0.25 * s, a01 / s, a02 / s];
  }
  if (b === 2) {
    const s = 2.0 * Math.sqrt(Math.max(1.0 + r11 - r00 - r22, 1e-300));
    return [d02 / s, a01 / s, 0.25 * s, a12 / s];
  }
  const s = 2.0 * Math.sqrt(Math.max(1.0 + r22 - r00 - r11, 1e-300));
  return [d10 / s, a02 / s, a12 / s, 0.25 * s];
}

function quaternionToRotation(q, out = new Float64Array(9)) {
  const [w, x, y, z] = q;
  out[0] = 1 - 2 * (y * y + z * z); out[1] = 2 * (x * y - w * z); out[2] = 2 * (x * z + w * y);
  out[3] = 2 * (x * y + w * z); out[4] = 1 - 2 * (x * x + z * z); out[5] = 2 * (y * z - w * x);
  out[6] = 2 * (x * z - w * y); out[7] = 2 * (y * z + w * x); out[8] = 1 - 2 * (x * x + y * y);
  return out;
}

/** nlerp of rotations (list of row-major 3x3) with weights: quaternions flipped into entry
 *  0's hemisphere, weighted sum, normalised (entry 0's should the sum vanish). */
export function mixRotations(rots, weights) {
  const q0 = rotationToQuaternion(rots[0]);
  const s = [0, 0, 0, 0];
  for (let i = 0; i < rots.length; i++) {
    const q = i === 0 ? q0 : rotationToQuaternion(rots[i]);
    const dot = q[0] * q0[0] + q[1] * q0[1] + q[2] * q0[2] + q[3] * q0[3];
    const sg = dot < 0 ? -weights[i] : weights[i];
    for (let c = 0; c < 4; c++) s[c] += sg * q[c];
  }
  const n = Math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2] + s[3] * s[3]);
  return quaternionToRotation(n > 1e-12 ? s.map((v) => v / n) : q0);
}

function mul3(a, b, out = new Float64Array(9)) {
  for (let i = 0; i < 3; i++) {
    for (let j = 0; j < 3; j++) {
      out[i * 3 + j] = a[i * 3] * b[j] + a[i * 3 + 1] * b[3 + j] + a[i * 3 + 2] * b[6 + j];
    }
  }
  return out;
}

function mulT3(a, b, out = new Float64Array(9)) { // a^T b
  for (let i = 0; i < 3; i++) {
    for (let j = 0; j < 3; j++) {
      out[i * 3 + j] = a[i] * b[j] + a[3 + i] * b[3 + j] + a[6 + i] * b[6 + j];
    }
  }
  return out;
}

function mv3(a, v) {
  return [a[0] * v[0] + a[1] * v[1] + a[2] * v[2], a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
    a[6] * v[0] + a[7] * v[1] + a[8] * v[2]];
}

function mtv3(a, v) { // a^T v
  return [a[0] * v[0] + a[3] * v[1] + a[6] * v[2], a[1] * v[0] + a[4] * v[1] + a[7] * v[2],
    a[2] * v[0] + a[5] * v[1] + a[8] * v[2]];
}

/** The pivot offsets o_i mixed as a turn about a joint (bone_blend.pivot_offsets). */
function pivotOffsets(offsets, locals, weights, mixed) {
  const M = offsets.length;
  const om = [0, 0, 0], rm = new Float64Array(9);
  for (let i = 0; i < M; i++) {
    for (let a = 0; a < 3; a++) om[a] += weights[i] * offsets[i][a];
    for (let a = 0; a < 9; a++) rm[a] += weights[i] * locals[i][a];
  }
  const N = new Float64Array(9), rhs = [0, 0, 0], dr = new Float64Array(9);
  for (let i = 0; i < M; i++) {
    const w = weights[i];
    for (let a = 0; a < 9; a++) dr[a] = locals[i][a] - rm[a];
    const dd = [offsets[i][0] - om[0], offsets[i][1] - om[1], offsets[i][2] - om[2]];
    for (let a = 0; a < 3; a++) {
      for (let c = 0; c < 3; c++) {
        N[a * 3 + c] += w * (dr[a] * dr[c] + dr[3 + a] * dr[3 + c] + dr[6 + a] * dr[6 + c]);
      }
      rhs[a] += w * (dr[a] * dd[0] + dr[3 + a] * dd[1] + dr[6 + a] * dd[2]);
    }
  }
  N[0] += EPS * EPS; N[4] += EPS * EPS; N[8] += EPS * EPS;
  // Cramer's rule: inverse columns are the cross products of the rows
  const c0 = [N[4] * N[8] - N[5] * N[7], N[5] * N[6] - N[3] * N[8], N[3] * N[7] - N[4] * N[6]];
  const c1 = [N[7] * N[2] - N[8] * N[1], N[8] * N[0] - N[6] * N[2], N[6] * N[1] - N[7] * N[0]];
  const c2 = [N[1] * N[5] - N[2] * N[4], N[2] * N[3] - N[0] * N[5], N[0] * N[4] - N[1] * N[3]];
  const det = N[0] * c0[0] + N[1] * c0[1] + N[2] * c0[2];
  const d = [0, 1, 2].map((a) => (c0[a] * rhs[0] + c1[a] * rhs[1] + c2[a] * rhs[2]) / det);
  const a = mv3(rm, d), b = mv3(mixed, d);
  return [om[0] - a[0] + b[0], om[1] - a[1] + b[1], om[2] - a[2] + b[2]];
}

/** Rotation and stretch of one captured frame's bones (K row-major 3x4, Float64Array(12K))
 *  given the pivots' `shape` (9K): {A, R (9K), S (9K)}, what `mixBones` needs of each mixed
 *  frame (cache it per frame). */
export function boneFactors(A, K, shape) {
  const R = new Float64Array(9 * K), S = new Float64Array(9 * K), L = new Float64Array(9);
  for (let k = 0; k < K; k++) {
    for (let a = 0; a < 3; a++) {
      for (let b = 0; b < 3; b++) L[a * 3 + b] = A[k * 12 + a * 4 + b];
    }
    const [r, s] = rotationStretch(L, shape.subarray(9 * k, 9 * k + 9));
    R.set(r, 9 * k);
    S.set(s, 9 * k);
  }
  return { A, R, S };
}

/** Rotation-aware mix (bone_blend.mix_bones) of the frames' `factors` (boneFactors) with
 *  `weights` (summing to one), pivots {centre (3K), parent (K; K = root), order (K)} ->
 *  out: K row-major 3x4 bones. */
export function mixBones(factors, weights, pivots, K, out = new Float32Array(12 * K)) {
  const M = factors.length;
  const { centre, parent, order } = pivots;
  const rot = new Float64Array(9 * K), mixed = new Float64Array(12 * K);
  const posedOf = (f, k, c) => {
    const A = f.A, o = k * 12;
    return [A[o] * c[0] + A[o + 1] * c[1] + A[o + 2] * c[2] + A[o + 3],
      A[o + 4] * c[0] + A[o + 5] * c[1] + A[o + 6] * c[2] + A[o + 7],
      A[o + 8] * c[0] + A[o + 9] * c[1] + A[o + 10] * c[2] + A[o + 11]];
  };
  for (let n = 0; n < K; n++) {
    const k = order[n], p = parent[k];
    const c = [centre[3 * k], centre[3 * k + 1], centre[3 * k + 2]];
    const S = new Float64Array(9);
    for (let i = 0; i < M; i++) {
      for (let a = 0; a < 9; a++) S[a] += weights[i] * factors[i].S[9 * k + a];
    }
    const Ri = factors.map((f) => f.R.subarray(9 * k, 9 * k + 9));
    let R, pos;
    if (p >= K) {
      R = mixRotations(Ri, weights);
      pos = pivotOffsets(factors.map((f) => posedOf(f, k, c)), Ri, weights, R);
    } else {
      const Rp = factors.map((f) => f.R.subarray(9 * p, 9 * p + 9));
      const locals = Ri.map((r, i) => mulT3(Rp[i], r));
      const ml = mixRotations(locals, weights);
      const rp = rot.subarray(9 * p, 9 * p + 9);
      R = mul3(rp, ml);
      const offs = factors.map((f, i) => {
        const a = posedOf(f, k, c), b = posedOf(f, p, c);
        return mtv3(Rp[i], [a[0] - b[0], a[1] - b[1], a[2] - b[2]]);
      });
      const o = mv3(rp, pivotOffsets(offs, locals, weights, ml));
      const at = posedOf({ A: mixed }, p, c);
      pos = [at[0] + o[0], at[1] + o[1], at[2] + o[2]];
    }
    rot.set(R, 9 * k);
    const lin = mul3(R, S);
    const lc = mv3(lin, c);
    for (let a = 0; a < 3; a++) {
      for (let b = 0; b < 3; b++) mixed[k * 12 + a * 4 + b] = lin[a * 3 + b];
      mixed[k * 12 + a * 4 + 3] = pos[a] - lc[a];
    }
  }
  for (let i = 0; i < 12 * K; i++) out[i] = mixed[i];
  return out;
}
