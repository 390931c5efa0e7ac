"""The dynsurf codec's sparse corrective: stored residuals of the few vertices and frames the
skin leaves above the max-error target.

A skin with a linear latent leaves a thin tail of vertices (loose cloth, extremities on
their most extreme frames) well above the mean error; no latent size affordable at a given
ratio closes it (docs/codec-dynsurf.md "Max error"). The corrective stores, for each stored
frame `f` that needs it, the residual `v_i(f) - skin(z_f)_i` of only the vertices above the
threshold, as int8 steps, keyed by that frame's latent `z_f`:

    decode(z) = skin(z) + sum_f phi(|z - z_f| / r_f) * delta_f

`r_f` is half the distance from `z_f` to the nearest other stored latent, so the supports of
two keys never overlap: at a stored frame's latent exactly its own residuals apply (phi = 1
for s <= 1/2), and along any latent path the correction fades smoothly (C1) to zero before
it reaches another frame's key (phi = 0 for s >= 1). It is pose-space deformation (Lewis et
al. 2000) with compactly supported kernels, one per corrected frame. The skin part stays
exactly linear; encoding stays the least-squares projection onto the skin (the corrective
is a function of the latent, not extra latent components).

What it stores (counted in `nbytes`): keys `(C, d)` float16 (float32 where float16 would
move a key out of its own full-weight region), radii `(C,)` float32, CSR offsets `(C + 1,)`
int32, vertex indices `(E,)` uint16 (uint32 beyond 65,536 vertices), residuals `(E, 3)` int8
and one float32 step: 5 bytes a vertex-frame plus 2d + 8 bytes a frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: residual steps of the int8 code (the residuals are ~1 % of the diagonal: a step of 1/127 of
#: the largest leaves < 0.01 % of the diagonal)
_LEVELS = 127
#: inside this fraction of its radius a key's correction applies in full
_FULL = 0.5
#: stored latents closer than this times (1 + |z|) are one pose: one key, radii set by the
#: next distinct pose (float32 rounding of an encoding is ~1e-7 of |z|)
_SAME = 1e-4


@dataclass(frozen=True)
class Corrective:
    """Sparse per-frame residuals keyed by latents (module docstring): `keys (C, d)`
    float16 or float32, `radius (C,)` float32, `offsets (C + 1,)` int64 into `vertex (E,)`
    int64 and `delta_q (E, 3)` int8, `step` the residual unit (delta = delta_q * step)."""

    keys: np.ndarray
    radius: np.ndarray
    offsets: np.ndarray
    vertex: np.ndarray
    delta_q: np.ndarray
    step: float

    def __post_init__(self) -> None:
        # loaded files are untrusted: every shape, order and index checked (ValueError)
        C = len(self.radius)
        if (self.keys.ndim != 2 or len(self.keys) != C or self.offsets.shape != (C + 1,)
                or self.vertex.ndim != 1 or self.delta_q.shape != (len(self.vertex), 3)):
            raise ValueError(f"inconsistent corrective: keys {self.keys.shape}, radius "
                             f"{self.radius.shape}, offsets {self.offsets.shape}, vertex "
                             f"{self.vertex.shape}, delta {self.delta_q.shape}")
        if (int(self.offsets[0]) != 0 or int(self.offsets[-1]) != len(self.vertex)
                or np.any(np.diff(self.offsets) < 0)):
            raise ValueError("corrective offsets must rise from 0 to the entry count")
        if not (np.isfinite(self.keys).all() and np.isfinite(self.radius).all()
                and np.all(self.radius > 0) and np.isfinite(self.step) and self.step > 0):
            raise ValueError("corrective keys, radii and step must be finite (radii, step > 0)")

    @property
    def frames(self) -> int:
        return int(len(self.radius))

    @property
    def entries(self) -> int:
        return int(len(self.vertex))

    def check(self, num_vertices: int, latent_dim: int) -> None:
        """ValueError unless the corrective fits a decoder of `num_vertices` and `latent_dim`."""
        if self.keys.shape[1] != latent_dim:
            raise ValueError(f"corrective keys have {self.keys.shape[1]} components, the "
                             f"latent {latent_dim}")
        if self.entries and (int(self.vertex.min()) < 0
                             or int(self.vertex.max()) >= num_vertices):
            raise ValueError(f"corrective vertex indices must be in [0, {num_vertices})")

    def weights(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` -> the keys' weights `(T, C)` float64 in [0, 1]: 1 within half a
        key's radius, a smoothstep to 0 at its radius (supports never overlap)."""
        z = np.asarray(latents, np.float64)
        k = self.keys.astype(np.float64)
        d2 = (z * z).sum(1)[:, None] - 2.0 * z @ k.T + (k * k).sum(1)[None, :]
        s = np.sqrt(np.maximum(d2, 0.0)) / self.radius.astype(np.float64)[None, :]
        u = np.clip((1.0 - s) / (1.0 - _FULL), 0.0, 1.0)
        return u * u * (3.0 - 2.0 * u)

    def add_to(self, latents: np.ndarray, frames: np.ndarray, scale: np.ndarray | None = None
               ) -> None:
        """Add the correction of latents `(T, d)` to decoded `frames (T, N, 3)` float32 in
        place, each row's correction times `scale (T,)` when given (a blend's weights)."""
        if not self.frames or not len(latents):
            return
        W = self.weights(latents)
        if scale is not None:
            W = W * np.asarray(scale, np.float64)[:, None]
        for t, c in zip(*np.nonzero(W), strict=True):
            a, b = int(self.offsets[c]), int(self.offsets[c + 1])
            frames[t, self.vertex[a:b]] += (
                (W[t, c] * self.step) * self.delta_q[a:b].astype(np.float64)
            ).astype(np.float32)

    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in self.arrays().values()))

    def arrays(self) -> dict[str, np.ndarray]:
        """As decoder.npz stores them: `corr_keys (C, d)` float32, `corr_radius (C,)`
        float32, `corr_offsets (C + 1,)` int32, `corr_vertex (E,)` uint16/uint32,
        `corr_delta_q (E, 3)` int8, `corr_step (1,)` float32; keys float16 or float32."""
        vdt = np.uint16 if self.entries == 0 or int(self.vertex.max()) < 65536 else np.uint32
        return {
            "corr_keys": self.keys if self.keys.dtype == np.float16 else np.asarray(
                self.keys, np.float32),
            "corr_radius": np.asarray(self.radius, np.float32),
            "corr_offsets": np.asarray(self.offsets, np.int32),
            "corr_vertex": np.asarray(self.vertex, vdt),
            "corr_delta_q": np.asarray(self.delta_q, np.int8),
            "corr_step": np.array([self.step], np.float32),
        }

    @classmethod
    def from_arrays(cls, a: dict[str, np.ndarray]) -> Corrective:
        """The inverse of `arrays`: `corr_keys (C, d)`, `corr_radius (C,)`, `corr_offsets
        (C + 1,)`, `corr_vertex (E,)`, `corr_delta_q (E, 3)`, `corr_step (1,)` (ValueError or
        KeyError on a malformed set)."""
        step = np.asarray(a["corr_step"], np.float32).reshape(-1)
        if step.shape != (1,):
            raise ValueError("corr_step must hold one value")
        keys = np.asarray(a["corr_keys"])
        if keys.dtype not in (np.float16, np.float32):
            raise ValueError(f"corr_keys must be float16 or float32, got {keys.dtype}")
        for name, kinds in (("corr_delta_q", (np.int8,)), ("corr_vertex", (np.uint16, np.uint32)),
                            ("corr_offsets", (np.int32,)), ("corr_radius", (np.float32,))):
            if np.asarray(a[name]).dtype not in kinds:  # no silent wrap-around on a cast
                raise ValueError(f"{name} has dtype {np.asarray(a[name]).dtype}")
        return cls(keys,
                   np.asarray(a["corr_radius"], np.float32),
                   np.asarray(a["corr_offsets"], np.int64),
                   np.asarray(a["corr_vertex"], np.int64),
                   np.asarray(a["corr_delta_q"], np.int8), float(step[0]))


def key_radii(keys: np.ndarray, latents: np.ndarray, own: np.ndarray) -> np.ndarray:
    """Half the distance from each key `keys (C, d)` to the nearest stored latent `latents
    (T, d)` other than its own row `own (C,)` (ignoring latents within `_SAME` of its scale:
    the same pose), `(C,)` float64; `inf` when there is no other latent."""
    k = keys.astype(np.float64)
    z = latents.astype(np.float64)
    out = np.full(len(k), np.inf)
    for a in range(0, len(k), 256):
        kb = k[a : a + 256]
        d2 = (kb * kb).sum(1)[:, None] - 2.0 * kb @ z.T + (z * z).sum(1)[None, :]
        d2[np.arange(len(kb)), own[a : a + 256]] = np.inf
        # latents closer than _SAME x their scale are one pose to the corrective (captures
        # hold poses: chickenCrossing has stored latents 7e-6 apart at |z| = 34, while
        # re-encoding a frame in another batch moves its latent by as much)
        same = (_SAME * (1.0 + np.sqrt((kb * kb).sum(1))))[:, None] ** 2
        d2 = np.where(d2 <= same, np.inf, d2)
        out[a : a + 256] = 0.5 * np.sqrt(np.maximum(d2.min(axis=1), 0.0))
    return out


def build_corrective(latents: np.ndarray, frame_entries: list[tuple[int, np.ndarray,
                                                                   np.ndarray]]
                     ) -> Corrective | None:
    """The corrective for the stored latents `latents (T, d)` and, per corrected frame,
    `(row into latents, vertices (e,) int, residuals (e, 3) float)`. A frame whose latent is
    the same pose as an earlier key's (within `_SAME`) is dropped: it decodes through that
    key. None when empty."""
    rows = [r for r, v, _ in frame_entries if len(v)]
    if not rows:
        return None
    z = np.asarray(latents, np.float64)
    keep: list[tuple[int, np.ndarray, np.ndarray]] = []
    for r, v, res in frame_entries:
        # a frame of the same pose as a kept key decodes through that key (its residuals
        # are the same to within the pose's difference)
        if len(v) and not any(np.linalg.norm(z[r] - z[k]) <= _SAME * (1.0 + np.linalg.norm(z[k]))
                              for k, _, _ in keep):
            keep.append((r, np.asarray(v, np.int64), np.asarray(res, np.float64)))
    own = np.array([r for r, _, _ in keep], np.int64)
    keys: np.ndarray = np.asarray(z[own], np.float32)
    radius = key_radii(keys, z, own)
    # float16 keys where every one stays well inside its own full-weight region
    k16 = keys.astype(np.float16)
    r16 = key_radii(k16, z, own)
    off = np.linalg.norm(k16.astype(np.float64) - z[own], axis=1)
    if np.isfinite(k16).all() and np.all(off <= 0.25 * _FULL * r16):
        keys, radius = k16, r16
    # a lone stored latent: any radius keeps it apart; take its own norm's scale
    radius = np.where(np.isfinite(radius), radius,
                      1.0 + np.linalg.norm(keys.astype(np.float64), axis=1))
    res_all = np.concatenate([res for _, _, res in keep])
    step = float(np.float32(max(float(np.abs(res_all).max()) / _LEVELS, 1e-30)))  # as stored
    q = np.clip(np.rint(res_all / step), -_LEVELS, _LEVELS).astype(np.int8)
    offsets = np.concatenate([[0], np.cumsum([len(v) for _, v, _ in keep])]).astype(np.int64)
    return Corrective(keys, radius.astype(np.float32), offsets,
                      np.concatenate([v for _, v, _ in keep]), q, step)


def corrective_bytes(entries: int, frames: int, latent_dim: int, num_vertices: int) -> int:
    """Bytes a corrective of `entries` vertex residuals over `frames` keys takes (as
    `Corrective.nbytes`), for choosing the latent size before building it."""
    vb = 2 if num_vertices <= 65536 else 4
    return entries * (vb + 3) + frames * (2 * latent_dim + 8) + 4 + 4 if frames else 0
