"""Point caches: positions only, the faces come from a template mesh (`--template`).

PC2 (Blender, 3ds Max), little-endian::

    char[12] "POINTCACHE2\\0"; int32 version (1); int32 points; float32 start frame;
    float32 sample rate (frame step); int32 samples; then float32 xyz, samples x points

MDD (LightWave, Blender), big-endian::

    int32 frames; int32 points; float32 time[frames] (seconds); then float32 xyz per frame

Blender's MDD exporter writes one extra leading "rest" frame after the times; it is detected
by the file size and skipped. Our MDD writer writes exactly `frames` frames."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from dynsurf.atomic import atomic_file
from dynsurf.data.formats.base import (
    Format,
    Progress,
    RawSequence,
    ReadOptions,
    WriteOptions,
    default_frame_names,
    no_progress,
)
from dynsurf.data.formats.pair import finish_pair
from dynsurf.errors import InputError, TopologyMismatchError

PC2_MAGIC = b"POINTCACHE2\0"
_PC2_HEADER = struct.Struct("<12siiffi")
_MDD_HEADER = struct.Struct(">ii")


def _size_and_head(path: Path) -> tuple[int, bytes]:
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(_PC2_HEADER.size)
    except OSError as e:
        raise InputError(f"unreadable ({e.strerror or e})", path=path) from None
    if size == 0:
        raise InputError("empty file", path=path)
    return size, head


def _pc2_header(head: bytes, size: int, path: Path) -> tuple[int, int]:
    if len(head) < _PC2_HEADER.size:
        raise InputError(f"too short for a PC2 header ({size} bytes)", path=path)
    magic, _version, points, _start, _rate, samples = _PC2_HEADER.unpack_from(head)
    if magic != PC2_MAGIC:
        raise InputError(f"not a PC2 point cache (magic {magic!r})", path=path)
    expected = _PC2_HEADER.size + samples * points * 12
    if points <= 0 or samples < 0 or size != expected:
        raise InputError(
            f"PC2 header says {samples} frames x {points} points ({expected} bytes), "
            f"file has {size} bytes (truncated or corrupt)",
            path=path,
        )
    return samples, points


def _mdd_layout(head: bytes, size: int, path: Path) -> tuple[int, int, int]:
    """(frames, points, byte offset of the first kept frame)."""
    if len(head) < _MDD_HEADER.size:
        raise InputError(f"too short for an MDD header ({size} bytes)", path=path)
    frames, points = _MDD_HEADER.unpack_from(head)
    if frames < 0 or points <= 0:
        raise InputError(f"not an MDD point cache (header {frames} frames, {points} points)",
                         path=path)
    body = _MDD_HEADER.size + 4 * frames
    exact = body + frames * points * 12
    if size == exact:
        return frames, points, body
    if size == exact + points * 12:  # Blender's leading rest frame
        return frames, points, body + points * 12
    raise InputError(
        f"MDD header says {frames} frames x {points} points ({exact} bytes), file has "
        f"{size} bytes (truncated or corrupt)",
        path=path,
    )


def probe_pointcache(path: Path) -> int:
    """Frame count of a PC2 or MDD cache from its header (checked against the file size)."""
    path = Path(path)
    size, head = _size_and_head(path)
    if path.suffix.lower() == ".pc2":
        return _pc2_header(head, size, path)[0]
    return _mdd_layout(head, size, path)[0]


def _read_floats(path: Path, dtype: str, count: int, offset: int) -> np.ndarray:
    """`count` values at `offset` (the layout was checked against the file size)."""
    try:
        out = np.fromfile(path, dtype=dtype, count=count, offset=offset)
    except OSError as e:
        raise InputError(f"unreadable ({e.strerror or e})", path=path) from None
    if len(out) != count:
        raise InputError("file changed while being read (truncated)", path=path)
    return out


# Template check: with the template's faces, an edge of the cache's frame 0 should have about
# the template's length (after scaling by the bounding-box ratio: the template may be in other
# units or another pose). Measured on the three real captures, any frame as template for frame
# 0: at most 0.34 % of edges change by more than 3x; a template whose vertex order differs
# (1 % of the vertices swapped) changes 1.8-2 %, a fully scrambled one 90-99 %.
TEMPLATE_EDGE_FACTOR = 3.0
TEMPLATE_MAX_BAD_EDGES = 0.01


def template_mismatch(template_vertices: np.ndarray, frame0: np.ndarray, faces: np.ndarray
                      ) -> float | None:
    """Fraction of the template's edges (vertices `(N, 3)`, faces `(F, 3)`) whose length in
    `frame0` `(N, 3)` differs by more than TEMPLATE_EDGE_FACTOR; None when it cannot be
    measured (NaN, empty or flat meshes)."""
    tv = np.asarray(template_vertices, np.float64)
    cv = np.asarray(frame0, np.float64)
    f = np.asarray(faces, np.int64)
    n = len(tv)
    if len(f) == 0 or f.ndim != 2 or f.shape[1] != 3 or f.min() < 0 or f.max() >= n:
        return None  # validation reports bad faces
    if not (np.isfinite(tv).all() and np.isfinite(cv).all()):
        return None  # validation reports NaN/Inf
    dt = float(np.linalg.norm(tv.max(0) - tv.min(0)))
    dc = float(np.linalg.norm(cv.max(0) - cv.min(0)))
    if dt <= 0 or dc <= 0:
        return None
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    lt = np.linalg.norm(tv[e[:, 0]] - tv[e[:, 1]], axis=1) * (dc / dt)
    lc = np.linalg.norm(cv[e[:, 0]] - cv[e[:, 1]], axis=1)
    bad = np.abs(lc - lt) > np.maximum((TEMPLATE_EDGE_FACTOR - 1) * lt, 1e-3 * dc)
    return float(bad.mean())


def _with_template(vertices: np.ndarray, path: Path, template: Path | None,
                   fps: float | None, progress: Progress) -> RawSequence:
    from dynsurf.data.formats.meshes import read_mesh  # one mesh file: faces for the cache

    if template is None:
        raise InputError(
            "a point cache holds positions only: give the mesh with its faces as --template",
            path=path,
        )
    tv, faces = read_mesh(Path(template))
    if len(tv) != vertices.shape[1]:
        raise TopologyMismatchError(
            f"template {template} has {len(tv)} vertices, the point cache has "
            f"{vertices.shape[1]} points",
            path=path,
        )
    if len(vertices):
        bad = template_mismatch(tv, vertices[0], faces)
        if bad is not None and bad > TEMPLATE_MAX_BAD_EDGES:
            raise TopologyMismatchError(
                f"template {template} does not fit the point cache: under the template's "
                f"faces {100 * bad:.1f}% of frame 0's edges are over "
                f"{TEMPLATE_EDGE_FACTOR:g}x longer or shorter than the template's own (the "
                f"same mesh stays under {100 * TEMPLATE_MAX_BAD_EDGES:g}%): another vertex "
                "order, or another mesh with the same vertex count",
                path=path,
            )
    progress(len(vertices))
    return RawSequence(
        vertices=vertices,
        faces=faces,
        source=path,
        frame_names=default_frame_names(len(vertices)),
        fps=fps,
        notes=[f"faces from template {template}"],
    )


def read_pc2(path: Path, template: Path | None = None, progress: Progress = no_progress
             ) -> RawSequence:
    """A PC2 cache: vertices `(T, N, 3)` float32, faces `(F, 3)` from `template`."""
    path = Path(path)
    finish_pair(path)  # an export interrupted mid-pair is finished first: never a mix
    size, head = _size_and_head(path)
    samples, points = _pc2_header(head, size, path)
    v = _read_floats(path, "<f4", samples * points * 3, _PC2_HEADER.size)
    return _with_template(v.reshape(samples, points, 3).astype(np.float32, copy=False), path,
                          template,
                          None, progress)


def read_mdd(path: Path, template: Path | None = None, progress: Progress = no_progress
             ) -> RawSequence:
    """An MDD cache: vertices `(T, N, 3)` float32, faces `(F, 3)` from `template`, fps from
    its frame times when they are evenly spaced."""
    path = Path(path)
    finish_pair(path)  # an export interrupted mid-pair is finished first: never a mix
    size, head = _size_and_head(path)
    frames, points, offset = _mdd_layout(head, size, path)
    times = _read_floats(path, ">f4", frames, _MDD_HEADER.size).astype(np.float64)
    v = _read_floats(path, ">f4", frames * points * 3, offset)
    fps = None
    dt = np.diff(times)
    if len(dt) and np.isfinite(dt).all() and np.all(dt > 0) and np.allclose(dt, dt[0],
                                                                            rtol=1e-3):
        fps = float(round(1.0 / float(dt.mean()), 3))
    # big-endian floats made native in place: a long cache is not held twice
    v = v.byteswap(inplace=True).view(v.dtype.newbyteorder()) if not v.dtype.isnative else v
    return _with_template(v.reshape(frames, points, 3).astype(np.float32, copy=False), path,
                          template, fps, progress)


def write_pc2(path: Path, vertices: np.ndarray, *, fps: float = 30.0) -> None:
    """Vertices `(T, N, 3)` as a PC2 cache (one sample per frame), written atomically."""
    v = np.ascontiguousarray(vertices, dtype="<f4")
    with atomic_file(path, "wb") as fh:
        fh.write(_PC2_HEADER.pack(PC2_MAGIC, 1, v.shape[1], 0.0, 1.0, v.shape[0]))
        fh.write(v.tobytes())


def write_mdd(path: Path, vertices: np.ndarray, *, fps: float = 30.0) -> None:
    """Vertices `(T, N, 3)` as an MDD cache (times `i / fps`, no rest frame), atomically."""
    v = np.ascontiguousarray(vertices, dtype=">f4")
    times = (np.arange(v.shape[0]) / float(fps)).astype(">f4")
    with atomic_file(path, "wb") as fh:
        fh.write(_MDD_HEADER.pack(v.shape[0], v.shape[1]))
        fh.write(times.tobytes())
        fh.write(v.tobytes())


def _read_pc2(path: Path, opts: ReadOptions) -> RawSequence:
    return read_pc2(path, opts.template, opts.progress)


def _read_mdd(path: Path, opts: ReadOptions) -> RawSequence:
    return read_mdd(path, opts.template, opts.progress)


def _write_pc2(path: Path, vertices: np.ndarray, faces: np.ndarray, opts: WriteOptions) -> None:
    write_pc2(path, vertices, fps=opts.fps)


def _write_mdd(path: Path, vertices: np.ndarray, faces: np.ndarray, opts: WriteOptions) -> None:
    write_mdd(path, vertices, fps=opts.fps)


FORMATS = (
    Format("pc2", (".pc2",), ".pc2 (with --template)", read=_read_pc2, probe=probe_pointcache,
           write=_write_pc2, needs_template=True),
    Format("mdd", (".mdd",), ".mdd (with --template)", read=_read_mdd, probe=probe_pointcache,
           write=_write_mdd, needs_template=True),
)
