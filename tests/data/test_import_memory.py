"""Importing a long motion holds it once: the peak of traced allocations (numpy's included;
memory-mapped pages are not allocations) stays close to one float32 copy of the motion,
whatever the input's dtype (docs/memory.md)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from dynsurf.data.dataset import Dataset
from dynsurf.data.importer import import_motions
from tests.synthetic import tube_faces

pytestmark = pytest.mark.slow

RINGS, POINTS, FRAMES = 10, 25, 16000  # 250 vertices: 48 MB as float32, 96 MB as float64


def _capture(path: Path, dtype: str) -> np.ndarray:
    n = RINGS * POINTS
    rng = np.random.default_rng(3)
    base = rng.normal(size=(n, 3))
    t = np.arange(FRAMES, dtype=np.float64)[:, None, None]
    v = (base[None] + 0.01 * np.sin(0.05 * t + base[None])).astype(dtype)
    with open(path, "wb") as fh:
        np.savez(fh, vertices=v, faces=tube_faces(RINGS, POINTS))
    return v


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_import_holds_a_long_motion_once(tmp_path: Path, dtype: str) -> None:
    src = tmp_path / f"long_{dtype}.npz"
    v = _capture(src, dtype)
    want = np.asarray(v, np.float32)
    del v
    once = FRAMES * RINGS * POINTS * 3 * 4
    tracemalloc.start()
    try:
        import_motions([src], tmp_path / "ds")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # one float32 copy plus bounded blocks (before: float64 read + float32 copy = 3x, or the
    # float32 copy + a (T, N, 3) finiteness mask = 1.3x)
    assert peak < 1.2 * once, f"peak {peak / 1e6:.1f} MB for a {once / 1e6:.1f} MB motion"
    seq = Dataset.open(tmp_path / "ds").motion("long_" + dtype)
    np.testing.assert_allclose(seq.captured(), want, atol=1e-5)


def test_a_non_finite_frame_is_still_named_on_append(tmp_path: Path) -> None:
    from dynsurf.errors import InputError

    v = np.zeros((600, 4, 3), np.float32)
    v[:, :, 0] = np.arange(600)[:, None]
    v[517, 2, 1] = np.nan
    with pytest.raises(InputError, match="NaN/Inf") as e, \
            Dataset.build(tmp_path / "ds", np.array([[0, 1, 2], [1, 2, 3]]), 4) as ds:
        ds.append_motion("m", v)
    assert e.value.frame == 517


@pytest.mark.parametrize("layout", ["fortran", "big-endian", "compressed"])
def test_other_npz_layouts_read_the_same_vertices(tmp_path: Path, layout: str) -> None:
    from dynsurf.data.formats.npz import read_npz

    rng = np.random.default_rng(1)
    v = rng.normal(size=(37, RINGS * POINTS, 3))
    faces = tube_faces(RINGS, POINTS)
    stored = {"fortran": np.asfortranarray(v), "big-endian": v.astype(">f8"),
              "compressed": v}[layout]
    path = tmp_path / "m.npz"
    with open(path, "wb") as fh:
        (np.savez_compressed if layout == "compressed" else np.savez)(
            fh, vertices=stored, faces=faces)
    raw = read_npz(path)
    assert raw.vertices.dtype == np.float32 and raw.vertices.flags.c_contiguous
    np.testing.assert_array_equal(raw.vertices, v.astype(np.float32))


@pytest.mark.parametrize("fmt", ["mdd", "usd"])
def test_point_cache_and_usd_readers_hold_the_motion_once(tmp_path: Path, fmt: str) -> None:
    from dynsurf.data.formats import read_raw, write_sequence

    rings, points, frames = 20, 25, 2000  # 12 MB as float32
    t = np.arange(frames, dtype=np.float64)[:, None, None]
    base = np.random.default_rng(4).normal(size=(rings * points, 3))
    v = (base[None] + 0.01 * np.sin(0.05 * t + base[None])).astype(np.float32)
    paths = write_sequence(tmp_path / f"m.{fmt}", v, tube_faces(rings, points), fmt)
    template = paths[1] if fmt == "mdd" else None
    once = v.nbytes
    tracemalloc.start()
    try:
        raw = read_raw(paths[0], template)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # before: MDD's big-endian floats and their native copy (2x); USD's list of frames, their
    # stack and its float32 copy (up to 3x)
    assert peak < 1.3 * once, f"{fmt}: peak {peak / 1e6:.1f} MB for {once / 1e6:.1f} MB"
    np.testing.assert_array_equal(raw.vertices, v)
