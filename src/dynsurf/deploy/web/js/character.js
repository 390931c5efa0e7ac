// The character's assets (written by dynsurf.deploy.web_assets): character.json + character.bin.
// loadCharacter(baseUrl) -> Character (see docs/web.md, "player"); decodeCentred(character, z)
// decodes one latent on the CPU with the same maths as the GPU shader.

import { LATENT_MIX, boneFactors, mixBones } from "./blend.js";
import { readFamilies } from "./families.js";

export const WEB_FORMAT = "dynsurf.web-character";
export const WEB_VERSION = 2;

const TYPED = {
  float32: Float32Array,
  float64: Float64Array,
  uint8: Uint8Array,
  uint16: Uint16Array,
  uint32: Uint32Array,
  float16: Uint16Array, // widened to Float32Array below
};

/** An asset that cannot be used: names the file and what is wrong. */
export class CharacterError extends Error {
  constructor(message) {
    super(message);
    this.name = "CharacterError";
  }
}

const F16_TABLE = (() => {
  const t = new Float32Array(65536);
  for (let h = 0; h < 65536; h++) {
    const sign = h & 0x8000 ? -1 : 1;
    const e = (h >> 10) & 0x1f;
    const m = h & 0x3ff;
    let v;
    if (e === 0) v = m * 2 ** -24;
    else if (e === 31) v = m ? NaN : Infinity;
    else v = (1 + m / 1024) * 2 ** (e - 15);
    t[h] = sign * v;
  }
  return t;
})();

/** IEEE half-precision bits -> Float32Array (exact: every half is a float). */
export function halfToFloat(bits) {
  const out = new Float32Array(bits.length);
  for (let i = 0; i < bits.length; i++) out[i] = F16_TABLE[bits[i]];
  return out;
}

function readArray(manifest, buffer, name, file) {
  const info = manifest.arrays?.[name];
  if (!info) throw new CharacterError(`${file}: no array ${JSON.stringify(name)}`);
  const Ctor = TYPED[info.dtype];
  if (!Ctor) throw new CharacterError(`${file}: array ${name} has unknown dtype ${info.dtype}`);
  const shape = info.shape;
  if (!Array.isArray(shape) || !shape.every((s) => Number.isInteger(s) && s >= 0)) {
    throw new CharacterError(`${file}: array ${name} has a bad shape`);
  }
  const count = shape.reduce((a, b) => a * b, 1);
  const { offset, bytes } = info;
  if (!Number.isInteger(offset) || offset < 0 || offset % Ctor.BYTES_PER_ELEMENT
      || bytes !== count * Ctor.BYTES_PER_ELEMENT || offset + bytes > buffer.byteLength) {
    throw new CharacterError(`${file}: array ${name} (offset ${offset}, ${bytes} bytes) lies `
      + `outside the ${buffer.byteLength}-byte payload or disagrees with its shape`);
  }
  const a = new Ctor(buffer, offset, count);
  return info.dtype === "float16" ? halfToFloat(a) : a;
}

function expectShape(file, name, got, want) {
  if (got.length !== want) {
    throw new CharacterError(`${file}: array ${name} has ${got.length} values, expected ${want}`);
  }
}

/** Character from a parsed character.json and the bytes of its payload. */
export function buildCharacter(manifest, buffer, file = "character.json", binFile = null) {
  if (manifest?.format !== WEB_FORMAT || manifest?.version !== WEB_VERSION) {
    throw new CharacterError(`${file}: not a ${WEB_FORMAT} v${WEB_VERSION} file `
      + `(format ${manifest?.format}, version ${manifest?.version}); rewrite it with dynsurf web`);
  }
  const bin = binFile ?? manifest.payload?.file ?? "character.bin";
  if (buffer.byteLength !== manifest.payload?.bytes) {
    throw new CharacterError(`${bin}: ${buffer.byteLength} bytes, ${file} says `
      + `${manifest.payload?.bytes} (truncated or modified)`);
  }
  const get = (name) => readArray(manifest, buffer, name, bin);
  const motionsInfo = manifest.motions;
  if (!Array.isArray(motionsInfo) || !motionsInfo.length) {
    throw new CharacterError(`${file}: no motions`);
  }
  const motions = motionsInfo.map((m) => m?.name);
  if (!motions.every((m) => typeof m === "string" && m)
      || new Set(motions).size !== motions.length) {
    throw new CharacterError(`${file}: motion names must be distinct non-empty strings`);
  }
  // keyed by motion name: no prototype, so no name can shadow anything
  const offsets = Object.create(null), frames = Object.create(null);
  const colors = Object.create(null);
  let total = 0;
  for (const m of motionsInfo) {
    if (m.offset !== total || !(Number.isInteger(m.frames) && m.frames > 0)) {
      throw new CharacterError(`${file}: motion ${m.name} starts at ${m.offset}, `
        + `expected ${total}`);
    }
    offsets[m.name] = m.offset;
    frames[m.name] = m.frames;
    colors[m.name] = m.color;
    total += m.frames;
  }
  const d = manifest.latent_dim;
  const N = manifest.num_vertices;
  const positive = (x) => Number.isInteger(x) && x > 0;
  if (!positive(d) || !positive(N) || !(manifest.fps > 0) || !(manifest.diagonal > 0)
      || !(manifest.size > 0) || !["x", "y", "z"].includes(manifest.up_axis)) {
    throw new CharacterError(`${file}: latent_dim, num_vertices, fps, diagonal, size or `
      + "up_axis is missing or invalid");
  }
  // the output rates the page takes (dynsurf.values.OUTPUT_FPS, as the CLI's --fps)
  const fps = manifest.ui?.fps;
  const rate = (x) => typeof x === "number" && Number.isFinite(x) && x > 0;
  if (!(rate(fps?.min) && rate(fps?.max) && fps.min <= fps.max && rate(fps?.default)
        && fps.default >= fps.min && fps.default <= fps.max)) {
    throw new CharacterError(`${file}: no valid "ui" fps range {min, max, default} (the output `
      + "rates the page takes); rewrite the site with dynsurf web");
  }
  const latents = get("latents");
  expectShape(bin, "latents", latents, total * d);
  const roots = get("roots");
  expectShape(bin, "roots", roots, total * 3);
  const faces = get("faces");
  expectShape(bin, "faces", faces, 3 * manifest.num_faces);
  for (let i = 0; i < faces.length; i++) {
    if (faces[i] >= N) throw new CharacterError(`${bin}: face index ${faces[i]} >= ${N} vertices`);
  }
  const decoder = makeDecoder(manifest.decoder, get, bin, N, d, latents);
  const graph = makeGraph(manifest.graph, get, bin, motions, total);
  const { families, restMotion } = readFamilies(manifest,
    manifest.arrays?.family_phase ? get("family_phase") : null, frames, file, CharacterError);
  let node = 0;
  motions.forEach((m, i) => {
    for (let k = 0; k < frames[m]; k++) graph.motionOfNode[node++] = i;
  });
  return {
    name: manifest.name,
    motions,
    fps: manifest.fps,
    upAxis: manifest.up_axis,
    units: manifest.units,
    numVertices: N,
    faces,
    latentDim: d,
    latents,
    roots,
    offsets,
    frames,
    totalFrames: total,
    diagonal: manifest.diagonal,
    size: manifest.size,
    colors,
    motionInfo: Object.assign(Object.create(null), Object.fromEntries(motionsInfo.map((m) => [
      m.name, { heading: m.heading ?? null, travel: +m.travel }]))),
    decoder,
    graph,
    families, // motion families (families.js), [] without
    restMotion, // where Player.stop() ends (docs/steering.md "Stop"), null if none
    ui: { fps: { min: fps.min, max: fps.max, default: fps.default } }, // output rates
  };
}

function makeDecoder(info, get, bin, N, d, latents) {
  if (info?.kind === "skin") {
    const K = info.num_bones, J = info.influences;
    const rest = get("rest"), index = get("index"), weightU8 = get("weight");
    const x0 = get("x0"), basis = get("basis");
    expectShape(bin, "rest", rest, N * 3);
    expectShape(bin, "index", index, N * J);
    expectShape(bin, "weight", weightU8, N * J);
    expectShape(bin, "x0", x0, K * 12);
    expectShape(bin, "basis", basis, d * K * 12);
    for (let i = 0; i < index.length; i++) {
      if (index[i] >= K) throw new CharacterError(`${bin}: bone index ${index[i]} >= ${K} bones`);
    }
    // the blend pivots (dynsurf.codec.skin.bone_blend.Pivots): parents before children
    const centre = get("pivot_centre"), parent = get("pivot_parent"), order = get("pivot_order");
    const shape = get("pivot_shape");
    expectShape(bin, "pivot_centre", centre, K * 3);
    expectShape(bin, "pivot_shape", shape, K * 9);
    expectShape(bin, "pivot_parent", parent, K);
    expectShape(bin, "pivot_order", order, K);
    const seen = new Uint8Array(K);
    for (let n = 0; n < K; n++) {
      const k = order[n];
      if (k >= K || seen[k] || (parent[k] < K && !seen[parent[k]]) || parent[k] > K) {
        throw new CharacterError(`${bin}: pivot_order/pivot_parent do not list every bone `
          + "once, parents first");
      }
      seen[k] = 1;
    }
    const pivots = { centre, shape, parent, order };
    const weight = new Float32Array(N * J);
    for (let i = 0; i < weight.length; i++) weight[i] = weightU8[i] / 255;
    const K12 = K * 12;
    // (K*12, d) copy of the basis: each bone parameter is one contiguous dot product with z
    const basisT = new Float64Array(K12 * d);
    for (let j = 0; j < d; j++) {
      for (let k = 0; k < K12; k++) basisT[k * d + j] = basis[j * K12 + k];
    }
    const zd = new Float64Array(d), d4 = d - (d & 3);
    // sum_j z_j basis_j of latent z into acc (four partial sums: no SIMD in JS, this doubles
    // the throughput)
    const linear = (z, acc) => {
      for (let j = 0; j < d; j++) zd[j] = z[j];
      for (let k = 0, o = 0; k < K12; k++, o += d) {
        let s0 = 0, s1 = 0, s2 = 0, s3 = 0, j = 0;
        for (; j < d4; j += 4) {
          s0 += zd[j] * basisT[o + j];
          s1 += zd[j + 1] * basisT[o + j + 1];
          s2 += zd[j + 2] * basisT[o + j + 2];
          s3 += zd[j + 3] * basisT[o + j + 3];
        }
        for (; j < d; j++) s0 += zd[j] * basisT[o + j];
        acc[k] = (s0 + s1) + (s2 + s3);
      }
      return acc;
    };
    // the linear part of each captured frame's bones, computed the first time it is needed
    const nodeLinear = new Map();
    const nodeBones = (n) => {
      let L = nodeLinear.get(n);
      if (L === undefined) {
        L = linear(latents.subarray(n * d, (n + 1) * d), new Float64Array(K12));
        nodeLinear.set(n, L);
      }
      return L;
    };
    // polar factors of each captured frame's bones, for blends (computed when first mixed)
    const nodeFactors = new Map();
    const factorsOf = (n) => {
      let f = nodeFactors.get(n);
      if (f === undefined) {
        const L = nodeBones(n), A = new Float64Array(K12);
        for (let k = 0; k < K12; k++) A[k] = Math.fround(x0[k] + L[k]);
        f = boneFactors(A, K, shape);
        nodeFactors.set(n, f);
      }
      return f;
    };
    const acc = new Float64Array(K12);
    return {
      kind: "skin", numBones: K, influences: J, rest, index, weight, weightU8, x0, basis, pivots,
      /** Affine bones of latent z: K row-major 3x4 matrices. A plain latent: x0 + sum_j z_j
       *  basis_j. A Player frame's latent mixes at most four captured frames (LATENT_MIX):
       *  one frame's bones are its cached linear part plus x0; several are blended like the
       *  Python codec's decode_mix (rotations on SO(3) down the bone tree, `mixBones`). */
      bones(z, out = new Float32Array(K12)) {
        const mix = LATENT_MIX.get(z);
        if (mix !== undefined && mix.length > 2) {
          const factors = [], weights = [];
          for (let i = 0; i < mix.length; i += 2) {
            factors.push(factorsOf(mix[i]));
            weights.push(mix[i + 1]);
          }
          return mixBones(factors, weights, pivots, K, out);
        }
        if (mix === undefined) {
          linear(z, acc);
        } else {
          acc.fill(0);
          for (let i = 0; i < mix.length; i += 2) {
            const w = mix[i + 1];
            if (w === 0) continue;
            const L = nodeBones(mix[i]);
            for (let k = 0; k < K12; k++) acc[k] += w * L[k];
          }
        }
        for (let k = 0; k < K12; k++) out[k] = x0[k] + acc[k];
        return out;
      },
    };
  }
  if (info?.kind === "linear") {
    const mean = get("mean"), basis = get("basis");
    expectShape(bin, "mean", mean, N * 3);
    expectShape(bin, "basis", basis, d * N * 3);
    return { kind: "linear", mean, basis };
  }
  throw new CharacterError(`${bin}: unknown decoder kind ${info?.kind}`);
}

function makeGraph(info, get, bin, motions, total) {
  const E = info.edges, nodes = info.nodes, M = motions.length;
  if (nodes !== total) {
    throw new CharacterError(`${bin}: graph has ${nodes} nodes, the motions ${total} frames`);
  }
  const src = get("edge_src"), dst = get("edge_dst"), kind = get("edge_kind");
  const cost = get("edge_cost"), bv = get("edge_bv"), cl = get("edge_cl"), yaw = get("edge_yaw");
  for (const [n, a] of [["edge_src", src], ["edge_dst", dst], ["edge_kind", kind],
    ["edge_cost", cost], ["edge_bv", bv], ["edge_cl", cl], ["edge_yaw", yaw]]) {
    expectShape(bin, n, a, E);
  }
  const warpU = get("warp_u"), warpV = get("warp_v");
  const warpOffsets = new Uint32Array(E + 1);
  for (let e = 0; e < E; e++) {
    if (src[e] >= nodes || dst[e] >= nodes || kind[e] > 2 || cl[e] < 1) {
      throw new CharacterError(`${bin}: edge ${e} is malformed`);
    }
    warpOffsets[e + 1] = warpOffsets[e] + cl[e];
  }
  expectShape(bin, "warp_u", warpU, warpOffsets[E]);
  expectShape(bin, "warp_v", warpV, warpOffsets[E]);
  const defaultNext = get("default_next"), nextEdge = get("next_edge");
  expectShape(bin, "default_next", defaultNext, nodes);
  expectShape(bin, "next_edge", nextEdge, nodes * M);
  const noEdge = info.no_edge;
  for (const [n, a] of [["default_next", defaultNext], ["next_edge", nextEdge]]) {
    for (let i = 0; i < a.length; i++) {
      if (a[i] >= E && a[i] !== noEdge) throw new CharacterError(`${bin}: ${n} names edge ${a[i]}`);
    }
  }
  for (let n = 0; n < nodes; n++) {
    if (defaultNext[n] === noEdge) throw new CharacterError(`${bin}: node ${n} has no next frame`);
  }
  const motionOfNode = new Uint16Array(nodes);
  return { nodes, edges: E, src, dst, kind, cost, bv, cl, yaw, warpU, warpV, warpOffsets,
    defaultNext, nextEdge, noEdge, motionOfNode, numMotions: M };
}

/** Fetch and check `baseUrl`character.json and its payload. */
export async function loadCharacter(baseUrl = "character/") {
  const base = baseUrl.endsWith("/") ? baseUrl : `${baseUrl}/`;
  const res = await fetch(`${base}character.json`);
  if (!res.ok) throw new CharacterError(`${base}character.json: HTTP ${res.status}`);
  let manifest;
  try {
    manifest = await res.json();
  } catch (e) {
    throw new CharacterError(`${base}character.json: not JSON (${e.message})`);
  }
  const bin = manifest?.payload?.file ?? "character.bin";
  if (!/^[A-Za-z0-9_][A-Za-z0-9_.-]*$/.test(bin)) {
    throw new CharacterError(`${base}character.json: payload name ${JSON.stringify(bin)} is not `
      + "a plain file name beside it");
  }
  const resBin = await fetch(`${base}${bin}`);
  if (!resBin.ok) throw new CharacterError(`${base}${bin}: HTTP ${resBin.status}`);
  return buildCharacter(manifest, await resBin.arrayBuffer(), `${base}character.json`,
    `${base}${bin}`);
}

/** Centred vertices (N*3) of latent z on the CPU: the shader's maths (skin or linear). */
export function decodeCentred(character, z, out = new Float32Array(character.numVertices * 3)) {
  const dec = character.decoder;
  const N = character.numVertices;
  if (dec.kind === "linear") {
    const d = character.latentDim, { mean, basis } = dec;
    const n3 = N * 3;
    const acc = new Float64Array(n3);
    for (let i = 0; i < n3; i++) acc[i] = mean[i];
    for (let j = 0; j < d; j++) {
      const zj = z[j], o = j * n3;
      for (let i = 0; i < n3; i++) acc[i] += zj * basis[o + i];
    }
    out.set(acc);
    return out;
  }
  const A = dec.bones(z, new Float32Array(dec.numBones * 12));
  const { rest, index, weight, influences: J } = dec;
  for (let i = 0; i < N; i++) {
    const x = rest[3 * i], y = rest[3 * i + 1], zz = rest[3 * i + 2];
    let px = 0, py = 0, pz = 0;
    for (let j = 0; j < J; j++) {
      const w = weight[i * J + j];
      if (w === 0) continue;
      const b = index[i * J + j] * 12;
      px += w * (A[b] * x + A[b + 1] * y + A[b + 2] * zz + A[b + 3]);
      py += w * (A[b + 4] * x + A[b + 5] * y + A[b + 6] * zz + A[b + 7]);
      pz += w * (A[b + 8] * x + A[b + 9] * y + A[b + 10] * zz + A[b + 11]);
    }
    out[3 * i] = px;
    out[3 * i + 1] = py;
    out[3 * i + 2] = pz;
  }
  return out;
}
