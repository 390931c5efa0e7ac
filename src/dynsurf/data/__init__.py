"""Captured motions on disk: the Dataset, the file formats, import and export, the
built-in sample character."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dynsurf.data.dataset import Dataset, DatasetMeta, Motion
    from dynsurf.data.formats import read_sequence, write_sequence
    from dynsurf.data.importer import import_motions
    from dynsurf.data.sample.generate import build_sample

#: exported name -> the module that defines it (imported on first use)
_HOME = {
    "Dataset": "dynsurf.data.dataset",
    "DatasetMeta": "dynsurf.data.dataset",
    "Motion": "dynsurf.data.dataset",
    "import_motions": "dynsurf.data.importer",
    "read_sequence": "dynsurf.data.formats",
    "write_sequence": "dynsurf.data.formats",
    "build_sample": "dynsurf.data.sample.generate",
}

__all__ = [
    "Dataset", "DatasetMeta", "Motion", "build_sample", "import_motions", "read_sequence",
    "write_sequence",
]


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
