"""A faster parser for anny's one-off first model build (same result, bit for bit).

On a machine without anny's cache, `anny.Anny(...)` parses ~1,100 gzip MakeHuman `.target`
files line by line, one `torch.as_tensor` per vertex: about 50 s of its ~55 s. Parsing each
file with `numpy.loadtxt` instead takes a few seconds. `faster_first_build()` swaps anny's
`full_model.load_blend_shape` for that parser while a model is built, and only when the
function still has the signature it was written against; the tests compare both parsers on
real target files. Nothing changes once anny's cache exists (the parser is not called).
"""

from __future__ import annotations

import contextlib
import gzip
import inspect
import io
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np

from dynsurf.errors import InvalidValueError

_SIGNATURE = ["filename", "vertices_count", "world_transformation", "dtype"]


def load_blend_shape(filename: str, vertices_count: int, world_transformation: Any,
                     dtype: Any) -> Any:
    """Drop-in for `anny.models.full_model.load_blend_shape`: lines ``index dx dy dz``."""
    import torch

    with open(filename, "rb") as fh:
        text = gzip.decompress(fh.read()).decode("ascii")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an empty target is valid: no offsets
        table = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2)
    blend = np.zeros((vertices_count, 3))
    if table.size:
        ids = table[:, 0].astype(np.int64)
        if (table.shape[1] != 4 or not np.array_equal(ids, table[:, 0])
                or ids.min() < 0 or ids.max() >= vertices_count):
            raise InvalidValueError(f"{filename}: malformed blend-shape target")
        # the last line of a repeated index wins, as in anny's line-by-line assignment
        _, last = np.unique(ids[::-1], return_index=True)
        keep = len(ids) - 1 - last
        blend[ids[keep]] = table[keep, 1:]
    return world_transformation.apply(torch.from_numpy(blend).to(dtype))


@contextlib.contextmanager
def faster_first_build() -> Iterator[bool]:
    """Use `load_blend_shape` inside anny while the block runs; yields whether it did."""
    try:
        from anny.models import full_model
    except ImportError:  # pragma: no cover - anny is a dependency
        yield False
        return
    original = getattr(full_model, "load_blend_shape", None)
    if original is None or list(inspect.signature(original).parameters) != _SIGNATURE:
        yield False
        return
    full_model.load_blend_shape = load_blend_shape
    try:
        yield True
    finally:
        full_model.load_blend_shape = original
