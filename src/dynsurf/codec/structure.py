"""What a codec *is*, for exporters that rebuild its decoder elsewhere (glTF, the web player).

Deploy code never opens a codec's files: it asks `decoder_structure(codec)` and gets one of

- `LinearStructure`: `decode(z) = mean + z @ basis` (PCA; the skinning codec expanded).
- `SkinStructure`: linear blend skinning whose bone parameters are linear in the latent,
  `bones(z) = x0 + sum_j z_j basis_j` and `v_i(z) = sum_k weight_ik A_{index_ik}(z) [rest_i; 1]`
  with `A_k` the 3x4 affine matrix of bone k (the skinning codec).

A codec that cannot be rebuilt from such a structure (the dense neural decoders) raises
`NotExportableError`, which names the codecs that can be exported."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from dynsurf.codec.bone_blend import Pivots, bone_pivots, mix_bones
from dynsurf.codec.corrective import Corrective
from dynsurf.errors import DynsurfError

#: registry names of the codecs whose decoder has an exportable structure
EXPORTABLE_CODECS = ("dynsurf", "pca")


class NotExportableError(DynsurfError):
    """The codec's decoder is not a linear or skinning structure (e.g. a neural network)."""


@dataclass(frozen=True)
class LinearStructure:
    """`decode(z) = (mean + z @ basis).reshape(N, 3)`.

    mean: `(N, 3)` float32; basis: `(d, N, 3)` float32 (exactly what the codec decodes with)."""

    mean: np.ndarray
    basis: np.ndarray

    @property
    def latent_dim(self) -> int:
        return int(self.basis.shape[0])

    def decode(self, z: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` -> frames `(T, N, 3)` float64 (reference maths for tests)."""
        z = np.atleast_2d(np.asarray(z, np.float64))
        return self.mean[None].astype(np.float64) + np.einsum(
            "td,dnc->tnc", z, self.basis.astype(np.float64)
        )


@dataclass(frozen=True)
class SkinStructure:
    """Linear blend skinning with bone parameters linear in the latent.

    rest:   `(N, 3)` float32 rest positions (dequantised exactly as the codec decodes them)
    index:  `(N, J)` int bone index per influence
    weight: `(N, J)` float32, rows sum to one; every weight is a multiple of 1/255
            (`weight_u8 = round(weight * 255)` is exact)
    x0:     `(K, 3, 4)` float32 affine bones at z = 0 (`A_k = [L_k | t_k]`)
    basis:  `(d, K, 3, 4)` float32 (the stored float16 values, widened)
    pivots: the bones' blend `Pivots` (parent bone and pivot per bone,
            `codec/bone_blend.py`), what `mix` needs; None = computed from rest/index/weight
    corrective: the stored residuals of the few vertex-frames the skin leaves above the
            codec's max-error target, keyed by latent (`codec/corrective.py`), added
            after skinning; None = a pure skin. An exporter that writes only the skin
            reproduces `decode` except at those vertex-frames."""

    rest: np.ndarray
    index: np.ndarray
    weight: np.ndarray
    x0: np.ndarray
    basis: np.ndarray
    pivots: Pivots | None = None
    corrective: Corrective | None = None

    @property
    def latent_dim(self) -> int:
        return int(self.basis.shape[0])

    @property
    def num_bones(self) -> int:
        return int(self.x0.shape[0])

    def bones(self, z: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` (or `(d,)`) -> affine bones `(T, K, 3, 4)` (or `(K, 3, 4)`) float64."""
        z = np.asarray(z, np.float64)
        out = self.x0.astype(np.float64) + np.tensordot(
            np.atleast_2d(z), self.basis.astype(np.float64), axes=(1, 0)
        )
        return out[0] if z.ndim == 1 else out

    def skin(self, bones: np.ndarray) -> np.ndarray:
        """Affine bones `(T, K, 3, 4)` -> frames `(T, N, 3)` float64 (reference maths)."""
        bones = np.asarray(bones, np.float64)
        single = bones.ndim == 3
        b = bones[None] if single else bones
        rh = np.concatenate([self.rest.astype(np.float64), np.ones((len(self.rest), 1))], axis=1)
        out = np.zeros((len(b), len(self.rest), 3))
        for j in range(self.index.shape[1]):
            a = b[:, self.index[:, j]]  # (T, N, 3, 4)
            out += self.weight[None, :, j, None] * np.einsum("tnca,na->tnc", a, rh)
        return out[0] if single else out

    def decode(self, z: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` -> frames `(T, N, 3)` float64 (reference maths for tests)."""
        z = np.atleast_2d(z)
        out = self.skin(self.bones(z))
        if self.corrective is not None:
            self.corrective.add_to(np.asarray(z, np.float64), out)
        return out

    def mix(self, z: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """The codec's blend: latents `(T, M, d)`, weights `(T, M)` -> frames `(T, N, 3)`
        float64, bones mixed on SO(3) down the `pivots` tree (reference maths for the exporters)."""
        z = np.asarray(z, np.float64)
        T, M, d = z.shape
        pivots = self.pivots
        if pivots is None:
            pivots = bone_pivots(self.rest, self.index, self.weight, self.num_bones)
        A = self.bones(z.reshape(T * M, d)).reshape(T, M, self.num_bones, 3, 4)
        out = self.skin(mix_bones(A, weights, pivots))
        if self.corrective is not None:
            w = np.asarray(weights, np.float64)
            for m in range(M):
                self.corrective.add_to(z[:, m], out, w[:, m])
        return out


DecoderStructure = LinearStructure | SkinStructure


@runtime_checkable
class ExportableCodec(Protocol):
    """A codec whose decoder can be rebuilt outside dynsurf."""

    name: str

    def decoder_structure(self) -> DecoderStructure: ...


def decoder_structure(codec: object) -> DecoderStructure:
    """The codec's exportable structure, or `NotExportableError` naming those that have one."""
    if isinstance(codec, ExportableCodec):
        return codec.decoder_structure()
    name = getattr(codec, "name", type(codec).__name__)
    raise NotExportableError(
        f"codec {name!r} has no exportable decoder (a neural network cannot be written as "
        f"morph targets or a skin); exportable codecs: {', '.join(EXPORTABLE_CODECS)}"
    )
