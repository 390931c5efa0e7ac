"""Fuzz every capture reader (NPZ, OBJ, PLY ascii/binary, PC2, MDD, USD text/crate): valid
small files, mutated bytes, lines and header numbers. Reading plus import validation must
either refuse with a DynsurfError or give a sequence that is well formed (float32 (T, N, 3),
finite, faces in range), never raise anything else, and never allocate much memory.

40 examples per reader by default (about 10 s in all); DYNSURF_FUZZ_EXAMPLES=500 for a
longer search (500 per reader found nothing on 2026-12-16, about 2 minutes)."""

from __future__ import annotations

import os
import tempfile
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynsurf.data.formats import read_raw, write_sequence
from dynsurf.data.formats.obj import format_obj
from dynsurf.data.formats.ply import format_ply
from dynsurf.data.validate import check_errors, check_warnings
from dynsurf.errors import DynsurfError
from tests.data.synthetic import grid, mdd_bytes, pc2_bytes, trimesh_ply

pytestmark = pytest.mark.slow

MAX_BYTES = 64e6  # traced peak per read; the files are a few KiB
NASTY_NUMBERS = [b"nan", b"-inf", b"1e308", b"-1", b"0", b"3.5", b"99999999999", b"2147483648",
                 b"-2147483649", b"1e-320", b"\xff", b"", b"0x10", b"1_0"]
NASTY_INTS = [-1, 0, 1, 2, 3, 2**31 - 1, -(2**31), 2**30, 10**9, 12, 13]

V, F = grid(3, 4, 3)


def _files(kind: str, folder: Path) -> tuple[bytes, Callable[[bytes], Path], Path | None]:
    """(valid bytes, write mutated bytes -> input path, template)."""
    template = None
    if kind in ("pc2", "mdd"):
        template = folder / "template.obj"
        template.write_bytes(format_obj(V[0], F))
    if kind in ("obj", "ply", "ply_ascii"):
        seq = folder / "seq"
        seq.mkdir()
        suffix = ".obj" if kind == "obj" else ".ply"
        for t in range(len(V)):
            if kind == "obj":
                data = format_obj(V[t], F)
            elif kind == "ply":
                data = format_ply(V[t], F)
            else:
                trimesh_ply(seq / "tmp.ply", V[t], F, "ascii")
                data = (seq / "tmp.ply").read_bytes()
            (seq / f"m_{t}{suffix}").write_bytes(data)
        (seq / "tmp.ply").unlink(missing_ok=True)
        target = seq / f"m_1{suffix}"  # the middle frame is mutated
        base = target.read_bytes()

        def write(data: bytes) -> Path:
            target.write_bytes(data)
            return seq
        return base, write, None
    path = folder / f"x.{kind}"
    if kind == "pc2":
        base = pc2_bytes(V)
    elif kind == "mdd":
        base = mdd_bytes(V)
    else:
        write_sequence(path, V, F, "usd" if kind.startswith("usd") else kind, fps=25.0)
        base = path.read_bytes()

    def write_file(data: bytes) -> Path:
        path.write_bytes(data)
        return path
    return base, write_file, template


_byte_edit = st.one_of(
    st.tuples(st.just("set"), st.floats(0, 1), st.integers(0, 255)),
    st.tuples(st.just("truncate"), st.floats(0, 1)),
    st.tuples(st.just("insert"), st.floats(0, 1), st.binary(min_size=1, max_size=8)),
    st.tuples(st.just("delete"), st.floats(0, 1), st.integers(1, 16)),
    st.tuples(st.just("int32"), st.integers(0, 40), st.sampled_from(NASTY_INTS),
              st.sampled_from(["<i4", ">i4"])),
)
_line_edit = st.one_of(
    st.tuples(st.just("dup_line"), st.floats(0, 1)),
    st.tuples(st.just("del_line"), st.floats(0, 1)),
    st.tuples(st.just("number"), st.floats(0, 1), st.sampled_from(NASTY_NUMBERS)),
    st.tuples(st.just("indent"), st.floats(0, 1)),
)


def _mutate(data: bytes, edits: list[tuple]) -> bytes:
    b = bytearray(data)
    for e in edits:
        where = int(e[1] * len(b)) if isinstance(e[1], float) else e[1]
        where = min(where, max(len(b) - 1, 0))
        kind = e[0]
        if kind == "set" and b:
            b[where] = e[2]
        elif kind == "truncate":
            del b[where:]
        elif kind == "insert":
            b[where:where] = e[2]
        elif kind == "delete":
            del b[where : where + e[2]]
        elif kind == "int32" and len(b) >= where + 4:
            b[where : where + 4] = np.array([e[2]], e[3]).astype(e[3]).tobytes()
        elif kind in ("dup_line", "del_line", "number", "indent"):
            lines = bytes(b).split(b"\n")
            i = min(int(e[1] * len(lines)), len(lines) - 1)
            if kind == "dup_line":
                lines.insert(i, lines[i])
            elif kind == "del_line":
                del lines[i]
            elif kind == "indent":
                lines[i] = b"  " + lines[i]
            else:
                tok = lines[i].split(b" ")
                j = min(int(e[1] * 997) % max(len(tok), 1), len(tok) - 1)
                tok[j] = e[2]
                lines[i] = b" ".join(tok)
            b = bytearray(b"\n".join(lines))
    return bytes(b)


def _check_read(path: Path, template: Path | None) -> None:
    tracemalloc.start()
    try:
        try:
            raw = read_raw(path, template, workers=1)
            check_errors(raw)
            check_warnings(raw)
        except DynsurfError:
            return
        finally:
            peak = tracemalloc.get_traced_memory()[1]
        assert peak < MAX_BYTES, f"{peak / 1e6:.0f} MB traced for a {path} read"
    finally:
        tracemalloc.stop()
    v, f = raw.vertices, raw.faces
    assert v.dtype == np.float32 and v.ndim == 3 and v.shape[2] == 3 and len(v) >= 2
    assert np.isfinite(v).all()
    assert f.ndim == 2 and f.shape[1] == 3 and len(f) > 0
    assert f.min() >= 0 and f.max() < v.shape[1]
    assert len(raw.frame_names) == len(v)


TEXT = ("obj", "ply_ascii", "usda")
KINDS = ["npz", "obj", "ply", "ply_ascii", "pc2", "mdd", "usda", "usdc"]


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=int(os.environ.get("DYNSURF_FUZZ_EXAMPLES", "40")), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_files_are_refused_or_read_correctly(kind: str, data: st.DataObject) -> None:
    edits = st.lists(st.one_of(_byte_edit, _line_edit) if kind in TEXT else _byte_edit,
                     min_size=1, max_size=3)
    chosen = data.draw(edits)
    with tempfile.TemporaryDirectory() as tmp:
        base, write, template = _files(kind, Path(tmp))
        _check_read(write(_mutate(base, chosen)), template)


def test_unmutated_files_read_exactly() -> None:
    """The fuzz starts from files that really are valid (else it would test nothing)."""
    for kind in KINDS:
        with tempfile.TemporaryDirectory() as tmp:
            base, write, template = _files(kind, Path(tmp))
            raw = read_raw(write(base), template, workers=1)
            check_errors(raw)
            np.testing.assert_allclose(raw.vertices, V, atol=1e-6, err_msg=kind)
            np.testing.assert_array_equal(raw.faces, F, err_msg=kind)


_DTYPES = st.sampled_from(["<f4", ">f8", "<f2", "<i4", ">u2", "u1", "?", "<c8", "<U3", "S2",
                           "<M8[s]"])
_SHAPES = st.lists(st.integers(0, 4), min_size=0, max_size=4).map(tuple)


@settings(max_examples=int(os.environ.get("DYNSURF_FUZZ_EXAMPLES", "40")), deadline=None)
@given(vshape=_SHAPES, vtype=_DTYPES, fshape=_SHAPES, ftype=_DTYPES,
       fps=st.one_of(st.none(), st.floats(allow_nan=True), st.sampled_from(["30", b"x"]),
                     st.lists(st.floats(0, 60), max_size=3)),
       names=st.one_of(st.none(), st.lists(st.text(max_size=4), max_size=4),
                       st.integers(-3, 3)),
       seed=st.integers(0, 2**16))
def test_npz_arrays_of_any_kind(vshape: tuple[int, ...], vtype: str, fshape: tuple[int, ...],
                                ftype: str, fps: object, names: object, seed: int) -> None:
    rng = np.random.default_rng(seed)
    arrays = {"vertices": (rng.random(vshape) * 4).astype(vtype),
              "faces": rng.integers(-1, 5, fshape).astype(ftype)}
    if fps is not None:
        arrays["fps"] = np.asarray(fps)
    if names is not None:
        arrays["frame_names"] = np.asarray(names)
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "x.npz"
        np.savez(p, **arrays)
        _check_read(p, None)


@settings(max_examples=int(os.environ.get("DYNSURF_FUZZ_EXAMPLES", "40")), deadline=None)
@given(edits=st.lists(st.one_of(_byte_edit, _line_edit), min_size=1, max_size=3))
def test_mutated_point_cache_templates(edits: list[tuple]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        _, write, template = _files("pc2", Path(tmp))
        assert template is not None
        template.write_bytes(_mutate(template.read_bytes(), edits))
        _check_read(write(pc2_bytes(V)), template)
