"""Codec names used by `--codec`, resolved lazily so a missing or heavy module costs nothing
until it is asked for."""

from __future__ import annotations

import importlib

from dynsurf.codec.base import Codec
from dynsurf.errors import DynsurfError, InputError

#: name -> "module:Class"
CODECS: dict[str, str] = {
    "dynsurf": "dynsurf.codec.skin.codec:DynsurfCodec",
    "paper": "dynsurf.codec.dense.paper:PaperVAECodec",
    "ae": "dynsurf.codec.dense.ae:AECodec",
    "pca": "dynsurf.codec.pca:PCACodec",
}

DEFAULT_CODEC = "dynsurf"


class CodecUnavailableError(DynsurfError):
    """A registered codec whose module cannot be imported (not installed / not written yet)."""


def get_codec_class(name: str) -> type[Codec]:
    """The Codec class registered under `name` (imported on first use)."""
    try:
        target = CODECS[name]
    except KeyError:
        raise InputError(
            f"unknown codec {name!r} (available: {', '.join(CODECS)})"
        ) from None
    module_name, class_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name is not None and module_name.startswith(e.name):
            raise CodecUnavailableError(
                f"codec {name!r} is not available: module {module_name} is missing"
            ) from e
        raise
    try:
        cls = getattr(module, class_name)
    except AttributeError:
        raise CodecUnavailableError(
            f"codec {name!r} is not available: {module_name} has no {class_name}"
        ) from None
    return cls
