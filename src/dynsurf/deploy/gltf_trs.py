"""Affine bones as glTF node chains: `A = [L | t]` with `L = U S V^T` (SVD) is exactly the
global transform of a parent node (T = t, R = U, S = S) with a child node (R = V^T).

The SVD is not unique (column order and signs, and a free rotation where singular values are
equal); a per-frame decomposition taken naively would make an engine's keyframe interpolation
and clip cross-fade wander. `decompose_clip` therefore keeps U and V rotations (a reflection,
det L < 0, becomes a negative scale), picks for every frame the one of the 96 equivalent
decompositions (a proper signed permutation P: U -> U P, V -> V P, S -> P^T S P, and a proper
sign pattern E moving signs between U's columns and S) closest to the previous frame, starts
each clip from the same reference (the bones at z = 0), and puts each quaternion in the
previous one's hemisphere. Exact at keyframes whatever the choice; the choice only shapes what
an engine makes of the frames in between (docs/formats.md measures it)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


def _proper_signed_permutations() -> np.ndarray:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            for col, (row, s) in enumerate(zip(perm, signs, strict=True)):
                P[row, col] = s
            if np.linalg.det(P) > 0:
                out.append(P)
    return np.asarray(out)  # (24, 3, 3)


_PERMS = _proper_signed_permutations()
W_S = 1.0  # weight of the singular values' continuity against U's and V's
#: sign patterns E (det +1) moving the signs of S between axes: U -> U E, S -> E S
_SIGNS = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], np.float64)


@dataclass(frozen=True)
class ClipTRS:
    """Per-frame node transforms of K bones (float64; glTF stores them as float32).

    parent_t (T, K, 3), parent_q (T, K, 4) xyzw, parent_s (T, K, 3), child_q (T, K, 4)."""

    parent_t: np.ndarray
    parent_q: np.ndarray
    parent_s: np.ndarray
    child_q: np.ndarray


def _svd_proper(L: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, 3, 3) -> U, S, V with U, V rotations and U diag(S) V^T = L (S[:, 2] may be < 0)."""
    U, S, Vt = np.linalg.svd(L)
    V = np.swapaxes(Vt, 1, 2).copy()
    U = U.copy()
    S = S.copy()
    for M in (U, V):
        flip = np.linalg.det(M) < 0
        M[flip, :, 2] *= -1.0
        S[flip, 2] *= -1.0
    return U, S, V


def _align(U: np.ndarray, S: np.ndarray, V: np.ndarray, U_prev: np.ndarray, V_prev: np.ndarray,
           S_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per bone, of the 96 equivalent decompositions (U P E, E P^T S P, V P: P a proper signed
    permutation, E a proper sign pattern), the one closest to the previous frame's U, V and S
    (relative to the bone's scale), so that TRS interpolation takes the short way."""
    K = len(U)
    Up = np.einsum("kij,pjl->kpil", U, _PERMS)  # (K, 24, 3, 3)
    Vp = np.einsum("kij,pjl->kpil", V, _PERMS)
    Sp = np.einsum("pij,ki->kpj", np.abs(_PERMS), S)  # (K, 24, 3)
    Ue = Up[:, :, None] * _SIGNS[None, None, :, None, :]  # (K, 24, 4, 3, 3): columns signed
    Se = Sp[:, :, None] * _SIGNS[None, None]  # (K, 24, 4, 3)
    scale = np.maximum(np.abs(S_prev).max(axis=1), 1e-12)[:, None, None]
    cost = (((Ue - U_prev[:, None, None]) ** 2).sum(axis=(-1, -2))
            + ((Vp - V_prev[:, None]) ** 2).sum(axis=(-1, -2))[:, :, None]
            + W_S * (((Se - S_prev[:, None, None]) / scale[..., None]) ** 2).sum(axis=-1))
    flat = cost.reshape(K, -1).argmin(axis=1)
    p, e = np.divmod(flat, len(_SIGNS))
    k = np.arange(K)
    return Ue[k, p, e], Se[k, p, e], Vp[k, p]


def _quats(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_quat()  # xyzw, as glTF


def _hemisphere(q: np.ndarray, prev: np.ndarray) -> np.ndarray:
    sign = np.where(np.einsum("kc,kc->k", q, prev) < 0, -1.0, 1.0)
    return q * sign[:, None]


def reference(x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                       np.ndarray]:
    """U, S, V and the quaternions of U and V^T for the bones `x0` (K, 3, 4): every clip
    starts aligned to these, so that frames of different clips decompose alike."""
    U, S, V = _svd_proper(np.asarray(x0, np.float64)[:, :, :3])
    return U, S, V, _quats(U), _quats(np.swapaxes(V, 1, 2))


def decompose_clip(bones: np.ndarray, x0: np.ndarray) -> ClipTRS:
    """Bones `(T, K, 3, 4)` of one clip -> continuous TRS keyframes of the 2-node chains."""
    bones = np.asarray(bones, np.float64)
    T, K = bones.shape[:2]
    U_prev, S_prev, V_prev, qp_prev, qc_prev = reference(x0)
    pt = bones[:, :, :, 3].copy()
    pq = np.empty((T, K, 4))
    ps = np.empty((T, K, 3))
    cq = np.empty((T, K, 4))
    for t in range(T):
        U, S, V = _svd_proper(bones[t, :, :, :3])
        U, S, V = _align(U, S, V, U_prev, V_prev, S_prev)
        qp = _hemisphere(_quats(U), qp_prev)
        qc = _hemisphere(_quats(np.swapaxes(V, 1, 2)), qc_prev)
        pq[t], ps[t], cq[t] = qp, S, qc
        U_prev, S_prev, V_prev, qp_prev, qc_prev = U, S, V, qp, qc
    return ClipTRS(pt, pq, ps, cq)


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) xyzw -> (..., 3, 3) (normalised first, as engines do)."""
    q = np.asarray(q, np.float64)
    shape = q.shape[:-1]
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(*shape, 3, 3)


def compose(trs: ClipTRS) -> np.ndarray:
    """The affine bones `(T, K, 3, 4)` the chains encode (the inverse of `decompose_clip`)."""
    L = quat_matrix(trs.parent_q) * trs.parent_s[..., None, :] @ quat_matrix(trs.child_q)
    return np.concatenate([L, trs.parent_t[..., None]], axis=-1)
