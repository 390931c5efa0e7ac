"""The stored decoder of the dynsurf codec: a quantised skin with a linear latent.

    bones(z) = X0 + sum_j z_j B_j          (4K x 3 affine bone parameters, linear in z)
    v(z)     = M @ bones(z)                (M: sparse skin, J weights per vertex)

so the skin decoder is *linear* in the latent (the optional corrective, `dynsurf_corrective.py`,
adds stored frames' residuals near their own latents): linear interpolation of latents is linear
interpolation of meshes (no extrapolation artefacts) and encoding is an exact least-squares
projection (through the dense `(d, 3N)` expansion, `dense_basis`, built on the first encode);
decoding runs through the sparse skin itself (`skin_kernel.py`).

What is stored (and counted by `nbytes`): rest pose as uint16 over its bounding box, bone
indices uint8 (uint16 beyond 256 bones), J-1 weights per vertex as uint8 (1/255 steps, the
last one implied by the sum), `B` float16, `X0` float32. Each stage after a quantisation is
re-solved against the data so it absorbs the rounding."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from dynsurf.codec.skin.decompose import Skin, solve_bones, update_rest

_WEIGHT_LEVELS = 255
_REST_LEVELS = 65535


def quantise_weights(weight: np.ndarray) -> np.ndarray:
    """Weights rounded to multiples of 1/255 that still sum to exactly one (largest remainder).
    `weight (N, J)` float -> `(N, J)` float32."""
    w = weight / np.maximum(weight.sum(axis=1, keepdims=True), 1e-30) * _WEIGHT_LEVELS
    low = np.floor(w)
    missing = np.rint(_WEIGHT_LEVELS - low.sum(axis=1)).astype(np.int64)
    order = np.argsort(-(w - low), axis=1, kind="stable")
    rows = np.arange(len(w))
    for j in range(w.shape[1]):
        low[rows, order[:, j]] += missing > j
    return low.astype(np.uint8)


@dataclass
class StoredSkin:
    """The per-vertex part of the decoder exactly as stored."""

    rest_q: np.ndarray  # (N, 3) uint16
    rest_lo: np.ndarray  # (3,) float32
    rest_step: np.ndarray  # (3,) float32
    index: np.ndarray  # (N, J) uint8 / uint16
    weight_q: np.ndarray  # (N, J-1) uint8; the last weight is 255 - sum

    @classmethod
    def from_skin(cls, skin: Skin, weight_q: np.ndarray) -> StoredSkin:
        """The stored form of `skin` with quantised weights `weight_q (N, J)` uint8: rest `(N,
        3)` as uint16 steps of its bounding box."""
        lo = skin.rest.min(axis=0).astype(np.float32)
        hi = skin.rest.max(axis=0).astype(np.float32)
        step = np.maximum((hi - lo) / _REST_LEVELS, np.float32(1e-12)).astype(np.float32)
        q = np.rint((skin.rest - lo) / step).clip(0, _REST_LEVELS).astype(np.uint16)
        idx_dtype = np.uint8 if skin.num_bones <= 256 else np.uint16
        return cls(q, lo, step, skin.index.astype(idx_dtype), weight_q[:, :-1].copy())

    def to_skin(self, num_bones: int) -> Skin:
        rest = self.rest_lo.astype(np.float64) + self.rest_q * self.rest_step.astype(np.float64)
        last = _WEIGHT_LEVELS - self.weight_q.astype(np.int64).sum(axis=1, keepdims=True)
        w = np.concatenate([self.weight_q.astype(np.int64), last], axis=1) / _WEIGHT_LEVELS
        return Skin(rest, self.index.astype(np.int64), w, num_bones)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays as decoder.npz stores them: `rest_q (N, 3)` uint16, `rest_lo`/`rest_step
        (3,)` float32, `bone_index (N, J)`, `bone_weight_q (N, J)` uint8."""
        return {
            "rest_q": self.rest_q,
            "rest_lo": self.rest_lo,
            "rest_step": self.rest_step,
            "bone_index": self.index,
            "bone_weight_q": self.weight_q,
        }


def quantised_skin(skin: Skin, frames: np.ndarray) -> StoredSkin:
    """Quantise weights, re-solve rest and bones for them, then quantise the rest pose.
    `frames (F, N, 3)` are the fit frames."""
    wq = quantise_weights(skin.weight)
    skin_w = Skin(skin.rest, skin.index, wq.astype(np.float64) / _WEIGHT_LEVELS, skin.num_bones)
    X = solve_bones(skin_w, frames)
    rest = update_rest(skin_w, frames, X)
    return StoredSkin.from_skin(Skin(rest, skin.index, skin_w.weight, skin.num_bones), wq)


def pca_metric(M: sp.csr_matrix) -> np.ndarray:
    """The lower Cholesky factor `L (4K, 4K)` of `MᵀM` (plus a tiny ridge) for the skin
    matrix `M (N, 4K)`: `||M x|| = ||Lᵀ x||`, the metric of `weighted_pca`."""
    K4 = M.shape[1]
    MtM = (M.T @ M).toarray()
    MtM += 1e-9 * np.trace(MtM) / K4 * np.eye(K4)
    return np.linalg.cholesky(MtM)


def bone_features(L: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Bone parameters `X (F, 4K, 3)` in the vertex metric: `Y (F, 12K)` = `Lᵀ x(t)` with
    `L (4K, 4K)` from `pca_metric`."""
    return np.einsum("ji,tjc->tic", L, X).reshape(len(X), -1)


def weighted_pca(M: sp.csr_matrix, X: np.ndarray, max_dim: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear latent for per-frame bone parameters `X (F, 4K, 3)`, optimal in *vertex* error.

    The vertex error of bone parameters is `||M (x - x*)||`, so PCA is done on `L^T x` with
    `M^T M = L L^T` and the components are mapped back. Returns `(x0 (4K,3), basis (dmax,4K,3),
    singular values (dmax,))`."""
    L = pca_metric(M)
    Y = bone_features(L, X)
    y0 = Y.mean(axis=0)
    _, S, Vt = np.linalg.svd(Y - y0, full_matrices=False)
    return _components(L, y0, S, Vt, max_dim)


#: the moments of bone features over some frames: (count, mean (12K,), scatter (12K, 12K)),
#: scatter = sum over the frames of (y - mean)(y - mean)ᵀ
Moments = tuple[int, np.ndarray, np.ndarray]


def moments_of(Y: np.ndarray) -> Moments:
    """The moments `(count, mean (12K,), scatter (12K, 12K))` of bone features `Y (F, 12K)`."""
    mean = Y.mean(axis=0)
    Yc = Y - mean
    return len(Y), mean, Yc.T @ Yc


def combine_moments(a: Moments, b: Moments) -> Moments:
    """The moments of two disjoint frame sets together (Chan et al.'s pairwise update: no
    cancellation however far the means are from zero). `mean (12K,)`, `scatter (12K, 12K)`;
    the order of the arguments is the order of the sum: combine in a fixed order."""
    na, ma, sa = a
    nb, mb, sb = b
    if na == 0:
        return b
    if nb == 0:
        return a
    n = na + nb
    delta = mb - ma
    return n, ma + delta * (nb / n), sa + sb + np.outer(delta, delta) * (na * nb / n)


def pca_from_moments(L: np.ndarray, moments: Moments, max_dim: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`weighted_pca` from the moments of the bone features (`moments_of` of chunks, summed
    with `combine_moments`) instead of all frames' bones at once: the same `(x0 (4K, 3),
    basis (dmax, 4K, 3), singular values (dmax,))` to float rounding, from an eigen-
    decomposition of the `(12K, 12K)` scatter. `L (4K, 4K)` from `pca_metric`."""
    n, y0, scatter = moments
    w, V = np.linalg.eigh(scatter)
    order = np.argsort(-w, kind="stable")[: min(n, len(w))]
    S = np.sqrt(np.clip(w[order], 0.0, None))
    return _components(L, y0, S, V[:, order].T, max_dim)


def bone_prior(L: np.ndarray, scatter: np.ndarray) -> np.ndarray:
    """The scatter `(12K, 12K)` of bone features (`bone_features` space) with each bone's own
    12 x 12 block of the bone parameters kept and the couplings between bones dropped, mapped
    back to the feature space: the bones' motion as if they moved independently, each within
    what the frames showed it doing. `L (4K, 4K)` from `pca_metric`."""
    K4 = len(L)
    T = np.kron(L.T, np.eye(3))  # y = T x, x the bone parameters flattened as (4K, 3)
    Tinv = np.kron(np.linalg.inv(L.T), np.eye(3))
    Sx = Tinv @ scatter @ Tinv.T
    P = np.zeros_like(Sx)
    for k in range(K4 // 4):
        b = slice(12 * k, 12 * k + 12)
        P[b, b] = Sx[b, b]
    return T @ P @ T.T


def pca_past_the_frames(L: np.ndarray, moments: Moments, max_dim: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`pca_from_moments`, then past the frames' span (at most `F - 1` directions) the
    directions of the independent-bones prior (`bone_prior`) in its complement, largest
    first: a bone pose that couples the bones as no training frame did (a frame the fit
    never saw) still has latent directions, and the first `F - 1` are the plain PCA's.
    Returns `(x0 (4K, 3), basis (dmax, 4K, 3), energies (dmax,))`, the energies the square
    roots of the training scatter along each component (0 past the span)."""
    n, y0, scatter = moments
    w, V = np.linalg.eigh(scatter)
    order = np.argsort(-w, kind="stable")
    w, V = w[order], V[:, order]
    rank = min(n - 1, int(np.sum(w > 1e-12 * max(float(w[0]), 1e-300))))
    rest = V[:, rank:]  # an orthonormal basis of the complement of the frames' span
    wp, U = np.linalg.eigh(rest.T @ bone_prior(L, scatter) @ rest)
    rest = rest @ U[:, np.argsort(-wp, kind="stable")]
    S = np.r_[np.sqrt(np.clip(w[:rank], 0.0, None)), np.zeros(rest.shape[1])]
    return _components(L, y0, S, np.concatenate([V[:, :rank], rest], axis=1).T, max_dim)


def _components(L: np.ndarray, y0: np.ndarray, S: np.ndarray, Vt: np.ndarray, max_dim: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    K4 = len(L)
    d = min(max_dim, len(S))
    comps = Vt[:d]
    # deterministic sign: largest-magnitude entry of each component positive
    piv = np.argmax(np.abs(comps), axis=1)
    comps = comps * np.sign(comps[np.arange(d), piv])[:, None]
    LinvT = np.linalg.inv(L.T)
    x0 = LinvT @ y0.reshape(K4, 3)
    basis = np.einsum("ij,djc->dic", LinvT, comps.reshape(d, K4, 3))
    return x0, basis, S[:d]


def dense_basis(skin: Skin, x0: np.ndarray, basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Expand the structured decoder into `(mean (3N,), basis (d, 3N))` float32."""
    M = skin.matrix()
    mean = (M @ x0).reshape(-1)
    d = len(basis)
    flat = basis.transpose(1, 0, 2).reshape(M.shape[1], d * 3)  # (4K, d*3)
    dense = (M @ flat).reshape(-1, d, 3).transpose(1, 0, 2).reshape(d, -1)
    return mean.astype(np.float32), np.ascontiguousarray(dense, dtype=np.float32)
