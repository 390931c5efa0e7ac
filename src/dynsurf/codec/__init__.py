"""The codec interface and the codecs (skin/: the default; dense/: the paper's VAE and AE;
pca.py)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dynsurf.codec.base import Codec, FitConfig
    from dynsurf.codec.registry import CODECS, DEFAULT_CODEC, get_codec_class

#: exported name -> the module that defines it (imported on first use)
_HOME = {
    "Codec": "dynsurf.codec.base",
    "FitConfig": "dynsurf.codec.base",
    "CODECS": "dynsurf.codec.registry",
    "DEFAULT_CODEC": "dynsurf.codec.registry",
    "get_codec_class": "dynsurf.codec.registry",
}

__all__ = ["CODECS", "Codec", "DEFAULT_CODEC", "FitConfig", "get_codec_class"]


def __getattr__(name: str) -> Any:
    """An exported name, from its module on first use (then cached here)."""
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
