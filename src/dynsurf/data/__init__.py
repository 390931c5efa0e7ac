"""Captured motions on disk: the Dataset, the file formats, import and export, the
built-in sample character."""

from __future__ import annotations

from typing import TYPE_CHECKING

from dynsurf.exports import lazy_exports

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


#: the names above, each imported from its module on first use (dynsurf/exports.py)
__getattr__, __dir__ = lazy_exports(__name__, _HOME, __all__)
