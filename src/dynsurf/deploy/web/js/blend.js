// Blend frames of a transition or loop edge (port of dynsurf.synth.blend): latents mixed along
// the stored DTW warp with smoothstep weights rising from 0 to 1.

/** How a Player frame's latent was made: latent -> [node0, w0, node1, w1, ...], the latent
 *  being sum_i w_i z[node_i] (before float32 rounding). The skin decoder's bones(z) uses it to
 *  combine cached per-node bones (bones are linear in z) instead of the full d x 12K product. */
export const LATENT_MIX = new WeakMap();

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
