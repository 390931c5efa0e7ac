"""Skinning decomposition (SSDR-like) of a mesh sequence: rest pose, K affine bones per frame
and at most J sparse, non-negative, partition-of-unity weights per vertex.

The model is `v_i(t) = sum_j w_ij A_{b_ij}(t) [r_i; 1]`. Every step is a closed-form or small
least-squares solve (alternating least squares), so a fit is deterministic and its cost is a
few GEMMs over the frames plus one tiny NNLS per vertex:

- init: k-means on vertex trajectories (vertices that move together share a bone), then
  per-cluster affine least squares for the bone transforms;
- weights: per vertex, the `candidates` bones that explain its trajectory best alone, NNLS with
  a sum-to-one penalty, keep the J largest and solve again;
- rest pose: per-vertex 3x3 least squares;
- bones: one normal-equation solve `(M^T M) X = M^T V` for all frames at once, where `M` is the
  sparse `(N, 4K)` matrix of weighted homogeneous rest positions (`v(t) = M @ X(t)`).

Arrays over frames are processed in blocks so memory stays bounded for long captures."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.cluster.vq import kmeans2
from scipy.optimize import nnls

#: frames per block for the per-frame accumulations (bounds memory: block x N x J x 12 doubles)
_MAX_BLOCK_FLOATS = 24_000_000
#: penalty weight (relative to the Gram diagonal) that enforces sum-to-one weights in NNLS
_SUM_PENALTY = 1e3
#: rows of the frame features per block in `farthest_frames`
_FEATURE_BLOCK = 1024


@dataclass
class Skin:
    """A skinning decomposition: `rest (N,3)`, `index (N,J)` int, `weight (N,J)` float."""

    rest: np.ndarray
    index: np.ndarray
    weight: np.ndarray
    num_bones: int

    def matrix(self) -> sp.csr_matrix:
        """Sparse `M (N, 4K)`: `v(t) = M @ X(t)` with `X[4k + a, c] = A_k(t)[c, a]`."""
        N, J = self.index.shape
        rh = np.concatenate([self.rest, np.ones((N, 1))], axis=1)
        rows = np.repeat(np.arange(N), J * 4)
        cols = (self.index[:, :, None] * 4 + np.arange(4)[None, None, :]).reshape(-1)
        vals = (self.weight[:, :, None] * rh[:, None, :]).reshape(-1)
        return sp.csr_matrix((vals, (rows, cols)), shape=(N, 4 * self.num_bones))


def _frame_block(N: int, width: int) -> int:
    return max(1, _MAX_BLOCK_FLOATS // max(1, N * width))


def feature_columns(num_vertices: int, seed: int) -> np.ndarray:
    """The vertices `(min(N, 512),)` int64, sorted, whose positions are the frames' features
    for `select_frames` (a seeded random subset)."""
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(num_vertices, size=min(num_vertices, 512), replace=False))


def farthest_frames(feat: np.ndarray, count: int) -> np.ndarray:
    """Farthest-point sampling of `count` rows of the frame features `feat (T, D)` (float32
    or float64, distances in float64, `_FEATURE_BLOCK` rows at a time), sorted indices
    `(count,)` int64; the first is the frame farthest from the mean."""
    T = len(feat)

    def dists(ref: np.ndarray) -> np.ndarray:
        out = np.empty(T)
        for a in range(0, T, _FEATURE_BLOCK):
            out[a : a + _FEATURE_BLOCK] = np.linalg.norm(
                np.asarray(feat[a : a + _FEATURE_BLOCK], np.float64) - ref, axis=1)
        return out

    chosen = [int(np.argmax(dists(feat.mean(axis=0, dtype=np.float64))))]
    dist = dists(np.asarray(feat[chosen[0]], np.float64))
    for _ in range(count - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, dists(np.asarray(feat[nxt], np.float64)))
    return np.sort(np.array(chosen))


def select_frames(parts: Sequence[np.ndarray], count: int, seed: int) -> np.ndarray:
    """Indices of `count` frames spread over the pose space (farthest-point sampling on a
    random subset of vertices), sorted, into the concatenation of `parts` (each `(T_i, N,
    3)`: the training frames, then the validation frames). All of them when there are not
    more than `count`. -> indices `(count,)` int64."""
    T = sum(len(p) for p in parts)
    if count >= T:
        return np.arange(T)
    cols = feature_columns(parts[0].shape[1], seed)
    # float32 features (the frames' own values; distances are taken in float64)
    feat = np.concatenate([np.asarray(p[:, cols], np.float32).reshape(len(p), -1)
                           for p in parts])
    return farthest_frames(feat, count)


def init_skin(frames: np.ndarray, num_bones: int, joints: int, seed: int) -> Skin:
    """Rigid-cluster start: rest = mean shape, one bone per k-means cluster of trajectories.
    `frames (F, N, 3)` float32."""
    T, N, _ = frames.shape
    step = max(1, T // 64)
    feat = np.asarray(frames[::step], np.float64).transpose(1, 0, 2).reshape(N, -1)
    with warnings.catch_warnings():  # an empty cluster just leaves a bone unused
        warnings.simplefilter("ignore")
        _, labels = kmeans2(feat, num_bones, minit="++", seed=np.random.default_rng(seed), iter=20)
    rest = np.asarray(frames, np.float64).mean(axis=0)
    index = np.repeat(labels[:, None], joints, axis=1)
    # the spare slots point at other bones with zero weight so that indices stay distinct
    for j in range(1, joints):
        index[:, j] = (labels + j) % num_bones
    weight = np.zeros((N, joints))
    weight[:, 0] = 1.0
    return Skin(rest, index.astype(np.int64), weight, num_bones)


@dataclass(frozen=True)
class BoneSolver:
    """The bones' normal equations for one fixed skin, factored once: `M (N, 4K)` (the
    skin matrix, `Skin.matrix`), its transpose `Mt (4K, N)` and the lower Cholesky factor
    `chol (4K, 4K)` of `MᵀM` plus a ridge. Small (N·J·4 non-zeros and (4K)² floats) and
    picklable: the fit sends it to the workers that solve frame chunks."""

    M: sp.csr_matrix
    Mt: sp.csr_matrix
    chol: np.ndarray

    @classmethod
    def of(cls, skin: Skin, ridge: float = 1e-7) -> BoneSolver:
        M = skin.matrix()
        MtM = (M.T @ M).toarray()
        MtM += ridge * np.trace(MtM) / len(MtM) * np.eye(len(MtM))
        return cls(M, M.T.tocsr(), np.linalg.cholesky(MtM))

    def solve(self, frames: np.ndarray) -> np.ndarray:
        """Least-squares bone parameters `X (T, 4K, 3)` float64 of frames `(T, N, 3)`."""
        M, chol, Mt = self.M, self.chol, self.Mt
        T, N, _ = frames.shape
        out = np.empty((T, M.shape[1], 3))
        block = _frame_block(N, 3)
        for a in range(0, T, block):
            fb = np.asarray(frames[a : a + block], np.float64)  # (b, N, 3)
            rhs = Mt @ fb.transpose(1, 0, 2).reshape(N, -1)  # (4K, b*3)
            y = np.linalg.solve(chol, rhs)
            x = np.linalg.solve(chol.T, y)
            out[a : a + block] = x.reshape(M.shape[1], -1, 3).transpose(1, 0, 2)
        return out

    def errors(self, frames: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Per-frame mean vertex distance `(T,)` of `frames (T, N, 3)` from the skin posed
        by bones `X (T, 4K, 3)` (data units)."""
        return frame_errors(self.M, frames, X)


def solve_bones(skin: Skin, frames: np.ndarray, ridge: float = 1e-7) -> np.ndarray:
    """Least-squares bone parameters `X (T, 4K, 3)` of every frame for a fixed skin."""
    return BoneSolver.of(skin, ridge).solve(frames)


def bones_as_matrices(X: np.ndarray) -> np.ndarray:
    """`(T, 4K, 3)` bone parameters -> `(T, K, 3, 4)` affine matrices."""
    T, K4, _ = X.shape
    return X.reshape(T, K4 // 4, 4, 3).transpose(0, 1, 3, 2)


def update_rest(skin: Skin, frames: np.ndarray, X: np.ndarray, ridge: float = 1e-9) -> np.ndarray:
    """Per-vertex least-squares rest positions for fixed weights and bones.
    `frames (F, N, 3)`, bones `X (F, 4K, 3)` -> rest `(N, 3)`."""
    A = bones_as_matrices(X)
    T, N, _ = frames.shape
    J = skin.index.shape[1]
    H = np.zeros((N, 3, 3))
    rhs = np.zeros((N, 3))
    block = _frame_block(N, J * 12)
    for a in range(0, T, block):
        Ab = A[a : a + block]
        G = np.einsum("nj,tnjca->tnca", skin.weight, Ab[:, skin.index])  # blended (b, N, 3, 4)
        L, g = G[..., :3], G[..., 3]
        fb = np.asarray(frames[a : a + block], np.float64)
        H += np.einsum("tnca,tncb->nab", L, L)
        rhs += np.einsum("tnca,tnc->na", L, fb - g)
    scale = np.trace(H, axis1=1, axis2=2)[:, None, None] / 3 + 1e-30
    H += ridge * scale * np.eye(3)
    return np.linalg.solve(H, rhs[..., None])[..., 0]


def _nnls_sum_to_one(Q: np.ndarray, q: np.ndarray) -> np.ndarray:
    """argmin w^T Q w - 2 q^T w  s.t. w >= 0, with a heavy penalty on (sum w - 1)^2."""
    s = np.trace(Q) / len(Q) + 1e-30
    Qa = Q / s + _SUM_PENALTY + 1e-9 * np.eye(len(Q))
    qa = q / s + _SUM_PENALTY
    L = np.linalg.cholesky(Qa)
    try:
        w, _ = nnls(L.T, np.linalg.solve(L, qa), maxiter=50 * len(Q))
    except RuntimeError:  # did not converge (nearly degenerate): best single bone
        w = np.zeros(len(Q))
        w[int(np.argmin(np.diag(Q) - 2 * q))] = 1.0
    return w


def update_weights(skin: Skin, frames: np.ndarray, X: np.ndarray, candidates: int) -> Skin:
    """Per-vertex sparse non-negative weights (at most J bones) for fixed rest and bones.
    `frames (F, N, 3)`, bones `X (F, 4K, 3)`; index and weight `(N, J)`."""
    A = bones_as_matrices(X)
    T, N, _ = frames.shape
    K, J = skin.num_bones, skin.index.shape[1]
    C = min(candidates, K)
    rh = np.concatenate([skin.rest, np.ones((N, 1))], axis=1)
    Hb = np.einsum("tkca,tlcb->klab", A, A)  # (K, K, 4, 4): sum_t A_k^T A_l
    # G[k, i, a] = sum_t (A_k(t)^T v_i(t))_a, as one GEMM over (t, c)
    Ar = A.transpose(1, 3, 0, 2).reshape(K * 4, T * 3)
    G = np.zeros((K * 4, N))
    block = _frame_block(N, 3)
    for a in range(0, T, block):
        fb = np.asarray(frames[a : a + block], np.float64)
        G += Ar[:, a * 3 : (a + len(fb)) * 3] @ fb.transpose(0, 2, 1).reshape(-1, N)
    q_all = np.einsum("kai,ia->ik", G.reshape(K, 4, N), rh)  # (N, K)
    diag = np.einsum("ia,kab,ib->ik", rh, Hb[np.arange(K), np.arange(K)], rh)
    cand = np.argsort(diag - 2 * q_all, axis=1, kind="stable")[:, :C]
    index = np.empty((N, J), np.int64)
    weight = np.empty((N, J))
    Q_all = np.empty((N, C, C))
    for a in range(0, N, 2048):
        cb = cand[a : a + 2048]
        Hsel = Hb[cb[:, :, None], cb[:, None, :]]  # (b, C, C, 4, 4)
        rb = rh[a : a + 2048]
        Q_all[a : a + 2048] = np.einsum("ia,iklab,ib->ikl", rb, Hsel, rb)
    for i in range(N):
        c = cand[i]
        Q = Q_all[i]
        w = _nnls_sum_to_one(Q, q_all[i, c])
        keep = np.sort(np.argsort(-w, kind="stable")[:J])
        c2 = c[keep]
        w2 = _nnls_sum_to_one(Q[np.ix_(keep, keep)], q_all[i, c2])
        index[i], weight[i] = c2, w2
    return Skin(skin.rest, index, weight, K)


def frame_errors(M: sp.csr_matrix, frames: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Per-frame mean vertex distance `(F,)` between `frames (F, N, 3)` and `M (N, 4K)`
    applied to bones `X (F, 4K, 3)` (data units)."""
    T = len(frames)
    out = np.empty(T)
    for t in range(T):
        rec = M @ X[t]
        out[t] = np.linalg.norm(rec - frames[t], axis=1).mean()
    return out


def skin_error(skin: Skin, frames: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Per-frame mean vertex distance of the skin with per-frame bones `X` (data units).
    `frames (F, N, 3)`, `X (F, 4K, 3)` -> `(F,)`."""
    return frame_errors(skin.matrix(), frames, X)


def vertex_max_errors(M: sp.csr_matrix, frames: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Largest distance over the frames `(N,)` (data units) of each vertex of `frames (F, N,
    3)` from `M (N, 4K)` applied to bones `X (F, 4K, 3)`: where the skin's worst vertices
    are, which a mean error hides."""
    out = np.zeros(M.shape[0])
    for t in range(len(frames)):
        np.maximum(out, np.linalg.norm(M @ X[t] - frames[t], axis=1), out=out)
    return out


def bone_seeds(rest: np.ndarray, err: np.ndarray, count: int, above: float, size: int
               ) -> list[np.ndarray]:
    """Vertex clusters `(size,)` int64 for up to `count` new bones, worst first: the `size`
    rest-pose neighbours of the worst vertex whose error `err (N,)` exceeds `above`, then of
    the worst one outside every cluster so far, and so on (each new bone goes to a distinct
    region). `rest (N, 3)`."""
    order = np.argsort(-err, kind="stable")
    free = np.ones(len(rest), bool)
    out: list[np.ndarray] = []
    for i in order:
        if len(out) >= count or err[i] <= above:
            break
        if not free[i]:
            continue
        dist = np.linalg.norm(rest - rest[i], axis=1)
        cluster = np.argsort(dist, kind="stable")[:size]
        out.append(np.sort(cluster))
        # the region it covers: twice its radius, so the next seed lies in another region
        free &= dist > 2.0 * dist[cluster[-1]]
    return out


def insert_bones(skin: Skin, clusters: list[np.ndarray]) -> Skin:
    """SSDR-style bone insertion: one new bone per vertex cluster `(n,)`, the cluster's
    vertices given to it whole (the others keep their weights), so the bone solve that
    follows fits it to them and frees the old bones from them; the weight update after that
    lets every vertex choose. Returns the skin with `K + len(clusters)` bones (index and
    weight `(N, J)`)."""
    K = skin.num_bones
    index, weight = skin.index.copy(), skin.weight.copy()
    for m, c in enumerate(clusters):
        index[c, 0] = K + m  # the other slots keep their (distinct) old bones, weight 0
        weight[c] = 0.0
        weight[c, 0] = 1.0
    return Skin(skin.rest, index, weight, K + len(clusters))
