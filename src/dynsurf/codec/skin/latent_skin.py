"""The default codec's stored model: a sparse skin (rest pose, bone indices and weights,
quantised) whose affine bones are a linear function of the latent, `bones(z) = x0 + z B`.
Decode, encode, the bone-space blend, the structure exporters read, and save/load live here;
`codec.py` adds the fit (`DynsurfCodec`), so the fit's passes (`passes.py`), its max-error
scan (`max_error.py`) and its bone insertion (`grow.py`) can name this class without a cycle.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Self

import numpy as np

from dynsurf.codec.arrays import load_arrays, load_codec_json, save_arrays, save_codec_json
from dynsurf.codec.base import (
    Codec,
    FitInfo,
    mix_inputs,
)
from dynsurf.codec.bone_blend import Pivots, bone_pivots, mix_bones
from dynsurf.codec.corrective import Corrective
from dynsurf.codec.skin.kernel import SkinDecoder
from dynsurf.codec.skin.linear import (
    StoredSkin,
    dense_basis,
)
from dynsurf.codec.structure import SkinStructure
from dynsurf.errors import FormatError, InputError

#: fit settings recorded in config() (model.json)
_RECORDED = ("fit_frames", "fit_includes_validation", "target", "slack", "sweeps",
             "max_error", "min_ratio", "kept", "ratio_fit")


class LatentSkin(Codec):
    """A skin with a linear latent (see the module docstring); abstract: `DynsurfCodec`
    fits one."""

    def __init__(self, stored: StoredSkin, num_bones: int, x0: np.ndarray, basis: np.ndarray,
                 corrective: Corrective | None = None):
        self._stored = stored
        self._corrective = corrective
        self._num_bones = int(num_bones)
        self._x0 = np.asarray(x0, np.float32)  # (4K, 3)
        self._basis_stored = np.asarray(basis, np.float16)  # (d, 4K, 3)
        skin = stored.to_skin(self._num_bones)
        K = self._num_bones
        # decode runs through the sparse skin (compiled kernels, see skin_kernel.py); bones
        # as (K, 3, 4) rows [L | t], from the stored X[4k + a, c] = A_k[c, a]
        self._decoder = SkinDecoder(
            skin.rest.astype(np.float32), skin.index, skin.weight.astype(np.float32),
            self._x0.reshape(K, 4, 3).transpose(0, 2, 1),
            self._basis_stored.astype(np.float32).reshape(-1, K, 4, 3).transpose(0, 1, 3, 2),
        )
        if corrective is not None:
            corrective.check(self.num_vertices, self.latent_dim)
        self._encoder: tuple[np.ndarray, np.ndarray] | None = None  # (mean, proj), lazily
        self._pivots: Pivots | None = None  # the blend tree (decode_mix), lazily
        self.fit_info: FitInfo = {}

    # ------------------------------------------------------------------ interface
    @property
    def latent_dim(self) -> int:
        return int(self._basis_stored.shape[0])

    @property
    def num_vertices(self) -> int:
        return int(self._stored.rest_q.shape[0])

    @property
    def num_bones(self) -> int:
        return self._num_bones

    @property
    def corrective(self) -> Corrective | None:
        """The stored residuals of the vertex-frames the skin left above the max-error
        target (`dynsurf_corrective.py`), or None (a pure skin)."""
        return self._corrective

    def _dense_expansion(self) -> tuple[np.ndarray, np.ndarray]:
        """`(mean (3N,), dense (d, 3N))` float32: the skin expanded into a linear basis (for
        the least-squares encoder and the fit's max-error scan; decode never needs it)."""
        skin = self._stored.to_skin(self._num_bones)
        return dense_basis(skin, self._x0.astype(np.float64), self._basis_stored.astype(np.float64))

    def _projection(self) -> tuple[np.ndarray, np.ndarray]:
        """`(mean (3N,), proj (3N, d))` float32 of the least-squares encoder, built on first
        use from the dense expansion of the skin (decode never needs it)."""
        if self._encoder is None:
            mean, dense = self._dense_expansion()
            gram = dense.astype(np.float64) @ dense.T.astype(np.float64)
            proj = np.ascontiguousarray((np.linalg.pinv(gram) @ dense).T, dtype=np.float32)
            self._encoder = (mean, proj)
        return self._encoder

    def encode(self, frames: np.ndarray) -> np.ndarray:
        """Centred frames `(T, N, 3)` (or `(N, 3)`) -> latents `(T, d)` (or `(d,)`) float32,
        least squares through the dense expansion of the skin."""
        f = np.asarray(frames, np.float32)
        single = f.ndim == 2
        x = f.reshape(1 if single else len(f), -1)
        if x.shape[1] != 3 * self.num_vertices:
            raise InputError(
                f"frames have {x.shape[1] // 3} vertices, codec has {self.num_vertices}"
            )
        mean, proj = self._projection()
        z = (x - mean) @ proj
        return z[0] if single else z

    def decode(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` / `(d,)` -> frames `(T, N, 3)` / `(N, 3)` float32: bones
        `x0 + z B`, then linear blend skinning (compiled kernels, no dense basis), plus the
        corrective's residuals near a corrected frame's latent."""
        z = np.asarray(latents, np.float32)
        if z.ndim not in (1, 2) or z.shape[-1] != self.latent_dim:
            raise InputError(f"latents must be (T, {self.latent_dim}) or ({self.latent_dim},), "
                             f"got {z.shape}")
        out = self._decoder.decode(z)
        if self._corrective is not None:
            self._corrective.add_to(z.reshape(-1, self.latent_dim),
                                    out.reshape(-1, *out.shape[-2:]))
        return out

    def nbytes(self) -> int:
        return int(sum(a.nbytes for a in self._arrays().values()))
    # ------------------------------------------------------------------ bone space
    def bones(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` (or `(d,)`) -> affine bones `(T, K, 3, 4)` (or `(K, 3, 4)`) float32,
        `A_k = [L_k | t_k]` mapping rest positions to posed ones: `bones(z) = x0 + z B`."""
        z = np.asarray(latents, np.float32)
        if z.ndim not in (1, 2) or z.shape[-1] != self.latent_dim:
            raise InputError(f"latents must be (T, {self.latent_dim}) or ({self.latent_dim},), "
                             f"got {z.shape}")
        return self._decoder.bones(z)

    def skin(self, bones: np.ndarray) -> np.ndarray:
        """Affine bones `(T, K, 3, 4)` (or `(K, 3, 4)`) -> centred frames `(T, N, 3)` (or
        `(N, 3)`) float32 by linear blend skinning with the stored rest pose and weights
        (the compiled kernel of `decode`); `skin(bones(z)) == decode(z)`."""
        A = np.asarray(bones, np.float32)
        if A.shape[-3:] != (self._num_bones, 3, 4) or A.ndim not in (3, 4):
            raise InputError(f"bones must be (T, {self._num_bones}, 3, 4), got {A.shape}")
        return self._decoder.skin(A)

    @property
    def pivots(self) -> Pivots:
        """The bones' blend hierarchy (parent per bone, joint pivots), computed from the
        stored skin on first use (`codec/bone_blend.py`): fits and decode-only users that
        never blend do not pay for it."""
        if self._pivots is None:
            skin = self._stored.to_skin(self._num_bones)
            self._pivots = bone_pivots(skin.rest, skin.index, skin.weight, self._num_bones)
        return self._pivots

    def decode_mix(self, latents: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Bone-space blend (`codec/bone_blend.py`): latents `(T, M, d)` (or `(M, d)`),
        weights `(T, M)` (or `(M,)`) -> frames `(T, N, 3)` (or `(N, 3)`) float32. Rotations
        are mixed on SO(3), stretch linearly, translation around each bone's pivot; a
        weight of one on a single entry reproduces `decode` of it (to float32 rounding)."""
        z, w, single = mix_inputs(latents, weights)
        T, M, d = z.shape
        if d != self.latent_dim:
            raise InputError(f"latents have {d} components, codec has {self.latent_dim}")
        if T and np.all(np.count_nonzero(w, axis=1) == 1) and np.all(w.max(axis=1) == 1.0):
            # every row is one captured frame, weight exactly one: plain decode, no blend
            out = self.decode(z[np.arange(T), np.argmax(w, axis=1)])
            return out[0] if single else out
        A = self.bones(z.reshape(T * M, d)).reshape(T, M, self._num_bones, 3, 4)
        out = self.skin(mix_bones(A, w, self.pivots).astype(np.float32))
        if self._corrective is not None:  # each entry's residuals times its blend weight
            for m in range(M):
                self._corrective.add_to(z[:, m], out, w[:, m])
        return out[0] if single else out


    def decoder_structure(self) -> SkinStructure:
        """The skin as stored: rest pose, bone indices and weights, bones(z) = x0 + z B.
        A sparse corrective (`--opt corrective=1`) is not part of it: a glTF skin and the web
        player's shader cannot carry it, so exporters are told once that the corrected
        vertex-frames show the skin alone."""
        if self._corrective is not None:
            warnings.warn(
                f"this model's sparse max-error corrective ({self._corrective.frames} frames, "
                f"{self._corrective.entries} vertex-frames) is not carried by the glTF skin or "
                "the web player: those vertex-frames show the skin alone there (fit with "
                "--opt corrective=0, the default, for outputs that agree everywhere)",
                stacklevel=2)
        skin = self._stored.to_skin(self._num_bones)
        K = self._num_bones
        x0 = self._x0.reshape(K, 4, 3).transpose(0, 2, 1)
        basis = self._basis_stored.astype(np.float32).reshape(-1, K, 4, 3).transpose(0, 1, 3, 2)
        return SkinStructure(
            rest=skin.rest.astype(np.float32),
            index=skin.index.astype(np.int64),
            weight=skin.weight.astype(np.float32),
            x0=np.ascontiguousarray(x0, np.float32),
            basis=np.ascontiguousarray(basis, np.float32),
            pivots=self.pivots,
            corrective=self._corrective,
        )

    def config(self) -> dict[str, Any]:
        return {
            "latent_dim": self.latent_dim,
            "bones": self._num_bones,
            "weights": int(self._stored.index.shape[1]),
            "corrective_frames": 0 if self._corrective is None else self._corrective.frames,
            **{k: v for k, v in self.fit_info.items() if k in _RECORDED},
        }

    def _arrays(self) -> dict[str, np.ndarray]:
        corr = {} if self._corrective is None else self._corrective.arrays()
        return {**self._stored.arrays(), "bones_mean": self._x0,
                "bones_basis": self._basis_stored, **corr}

    def save(self, directory: Path) -> None:
        directory = Path(directory)
        save_arrays(directory / "decoder.npz", self._arrays())
        save_codec_json(directory, self.name, self.config())

    @classmethod
    def load(cls, directory: Path) -> Self:
        directory = Path(directory)
        cfg = load_codec_json(directory, cls.name)
        a = load_arrays(directory / "decoder.npz")
        try:
            stored = StoredSkin(
                a["rest_q"], a["rest_lo"], a["rest_step"], a["bone_index"], a["bone_weight_q"]
            )
            # decoders written before the corrective have none (a pure skin)
            corr = Corrective.from_arrays(a) if "corr_keys" in a else None
            codec = cls(stored, int(cfg["bones"]), a["bones_mean"], a["bones_basis"], corr)
        except (KeyError, ValueError, IndexError) as e:
            raise FormatError(f"{directory / 'decoder.npz'}: not a dynsurf decoder ({e})") from e
        return codec
