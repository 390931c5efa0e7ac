"""`paper`: the variational autoencoder of Sec 3.3, as specified (see dense.py)."""

from __future__ import annotations

from typing import ClassVar

from dynsurf.codec.dense.network import DenseCodec


class PaperVAECodec(DenseCodec):
    """VAE: 128-d latent (mean + log-variance), prior N(0, I), Eq 4 loss, SGD momentum 0.9."""

    name: ClassVar[str] = "paper"
    variational: ClassVar[bool] = True
