"""Wavefront OBJ, one mesh per file, read in the file's own `v` order.

trimesh's OBJ loader may split or merge vertices by texture coordinate or normal, and is
~30 ms per 10k-vertex frame; capture data needs the exact `v` order (vertex i of frame t is
vertex i of frame t+1) and hundreds of frames per second. So OBJ is parsed here with numpy:
the `v` lines are located with a vectorised scan and converted in one `np.fromstring` call;
face lines are parsed once per sequence and later frames only compare their face bytes.
Polygons with more than 3 corners are fan-triangulated (0, i, i+1)."""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynsurf.errors import InputError

_SLASH_TAIL = re.compile(rb"/\S*")


@dataclass
class ObjFrame:
    vertices: np.ndarray  # (N, 3) float32, file order
    face_bytes: bytes  # raw bytes of every `f` line: equal bytes => equal connectivity
    faces: np.ndarray | None  # (F, 3) int32, parsed only when asked for


def _line_table(buf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive, without newline) offsets of every line."""
    nl = np.flatnonzero(buf == 10)
    ends = nl if len(nl) and nl[-1] == len(buf) - 1 else np.append(nl, len(buf))
    starts = np.concatenate([[0], ends[:-1] + 1])
    return starts, ends


def _runs(idx: np.ndarray) -> list[tuple[int, int]]:
    """Consecutive runs of line indices as (first, last) pairs."""
    if len(idx) == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) != 1)
    firsts = np.concatenate([[idx[0]], idx[breaks + 1]])
    lasts = np.concatenate([idx[breaks], [idx[-1]]])
    return list(zip(firsts.tolist(), lasts.tolist(), strict=True))


def _floats(text: bytes) -> np.ndarray | None:
    """Whitespace-separated numbers, or None if anything else is in the text."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return np.fromstring(text, dtype=np.float64, sep=" ")
        except (ValueError, DeprecationWarning):
            return None


def _parse_vertices_slow(lines: list[bytes], path: Path) -> np.ndarray:
    out = np.empty((len(lines), 3), np.float64)
    for i, line in enumerate(lines):
        tok = line.split(b"#", 1)[0].split()
        try:
            out[i] = [float(t) for t in tok[1:4]]
        except (ValueError, IndexError) as e:
            raise InputError(f"bad vertex line {line[:60]!r} ({e})", path=path) from None
        if len(tok) < 4:
            raise InputError(f"vertex line with fewer than 3 coordinates: {line[:60]!r}", path=path)
    return out


def _parse_faces(lines: list[bytes], v_before: np.ndarray, path: Path) -> np.ndarray:
    """Face lines to triangles; handles a/b/c tokens, negative (relative) indices, polygons."""
    text = b"\n".join(lines)
    if b"-" not in text:
        flat = _floats(_SLASH_TAIL.sub(b"", text).replace(b"f", b" "))
        if flat is not None and len(flat) == 3 * len(lines):
            return (flat.reshape(-1, 3) - 1).astype(np.int64)
    tris: list[tuple[int, int, int]] = []
    for line, nv in zip(lines, v_before.tolist(), strict=True):
        tok = line.split(b"#", 1)[0].split()[1:]
        try:
            idx = [int(t.split(b"/", 1)[0]) for t in tok]
        except ValueError:
            raise InputError(f"bad face line {line[:60]!r}", path=path) from None
        if len(idx) < 3:
            raise InputError(f"face with fewer than 3 corners: {line[:60]!r}", path=path)
        idx = [i - 1 if i > 0 else nv + i if i < 0 else -1 for i in idx]
        tris.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1))
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


def parse_obj(data: bytes, path: Path, *, want_faces: bool = True) -> ObjFrame:
    """Parse one OBJ file's bytes (vertices in `v` order; faces 0-based, int64)."""
    if not data.strip():
        raise InputError("empty file", path=path)
    buf = np.frombuffer(data, np.uint8)
    starts, ends = _line_table(buf)
    n = len(buf)
    c0 = buf[np.minimum(starts, n - 1)]
    c1 = np.where(starts + 1 < n, buf[np.minimum(starts + 1, n - 1)], 10)
    blank = (c1 == 32) | (c1 == 9)
    is_v = (c0 == ord("v")) & blank
    is_f = (c0 == ord("f")) & blank
    v_idx = np.flatnonzero(is_v)
    if len(v_idx) == 0:
        raise InputError("no vertices ('v' lines) found: not an OBJ mesh?", path=path)

    v_runs = _runs(v_idx)
    text = b" ".join(data[starts[a] : ends[b]] for a, b in v_runs)
    flat = _floats(text.replace(b"v", b" "))
    nv = len(v_idx)
    verts: np.ndarray | None = None
    if flat is not None and len(flat) % nv == 0 and len(flat) // nv in (3, 4, 6, 7):
        verts = flat.reshape(nv, -1)[:, :3]
    if verts is None:  # comments at line ends, mixed colour/no-colour lines, ...
        verts = _parse_vertices_slow([data[starts[i] : ends[i]] for i in v_idx.tolist()], path)

    f_idx = np.flatnonzero(is_f)
    face_bytes = b"\n".join(data[starts[a] : ends[b]] for a, b in _runs(f_idx))
    faces = None
    if want_faces:
        f_lines = [data[starts[i] : ends[i]] for i in f_idx.tolist()]
        v_before = np.cumsum(is_v)[f_idx] if len(f_idx) else np.zeros(0, np.int64)
        faces = _parse_faces(f_lines, v_before, path)
    return ObjFrame(np.ascontiguousarray(verts, dtype=np.float32), face_bytes, faces)


def read_obj(path: Path, *, want_faces: bool = True) -> ObjFrame:
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise InputError(f"unreadable ({e.strerror or e})", path=path) from None
    return parse_obj(data, Path(path), want_faces=want_faces)


def obj_face_text(faces: np.ndarray) -> bytes:
    """The `f` lines of a triangle mesh (1-based), computed once per sequence."""
    f = np.asarray(faces, dtype=np.int64) + 1
    return (("f %d %d %d\n" * len(f)) % tuple(f.ravel().tolist())).encode()


def format_obj(vertices: np.ndarray, faces: np.ndarray, face_text: bytes | None = None) -> bytes:
    """OBJ text with 9 significant digits: float32 values survive the round trip exactly."""
    v = np.asarray(vertices, dtype=np.float32).astype(np.float64)
    text = "\n".join(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v.tolist())
    return b"# dynsurf\n" + text.encode() + b"\n" + (face_text or obj_face_text(faces))
