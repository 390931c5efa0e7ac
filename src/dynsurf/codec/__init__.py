"""The codec interface and the codecs (skin/: the default; dense/: the paper's VAE and AE;
pca.py)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dynsurf.exports import lazy_exports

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


#: the names above, each imported from its module on first use (dynsurf/exports.py)
__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)
