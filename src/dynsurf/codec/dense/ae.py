"""`ae`: the plain autoencoder of Sec 3.2 (the VAE's shape, no sampling, no KL term)."""

from __future__ import annotations

from typing import ClassVar

from dynsurf.codec.dense.network import DenseCodec


class AECodec(DenseCodec):
    name: ClassVar[str] = "ae"
    variational: ClassVar[bool] = False
