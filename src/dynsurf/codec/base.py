"""The Codec interface: every compact representation (paper VAE, AE, PCA, ours) speaks it.

Frames given to and returned by a codec are *centred* vertices `(T, N, 3)` float32 in dataset
units; latents are `(T, d)` float32. `nbytes()` accounts honestly for what must ship to
decode: the decoder's parameters as stored (at their stored precision). The latents' bytes
are counted by the model that holds them, not by the codec."""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar

import numpy as np


class Codec(ABC):
    #: registry name used by `--codec`
    name: ClassVar[str]

    @property
    @abstractmethod
    def latent_dim(self) -> int: ...

    @property
    @abstractmethod
    def num_vertices(self) -> int: ...

    @abstractmethod
    def encode(self, frames: np.ndarray) -> np.ndarray:
        """Centred frames `(T, N, 3)` -> latents `(T, d)` (the posterior mean for a VAE)."""

    @abstractmethod
    def decode(self, latents: np.ndarray) -> np.ndarray:
        """Latents `(T, d)` (or `(d,)`) -> centred frames `(T, N, 3)` (or `(N, 3)`)."""

    @abstractmethod
    def nbytes(self) -> int:
        """Bytes of the decoder as it is stored: what a player must load besides latents."""

    @abstractmethod
    def save(self, directory: Path) -> None:
        """Write the codec's parameters into `directory` (which exists)."""

    @classmethod
    @abstractmethod
    def load(cls, directory: Path) -> Codec: ...

    def config(self) -> dict[str, Any]:
        """Hyper-parameters worth recording in model.json."""
        return {}
