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
from dynsurf.data.formats.base import Progress, RawSequence, default_frame_names, no_progress
from dynsurf.errors import InputError, TopologyMismatchError

PC2_MAGIC = b"POINTCACHE2\0"
_PC2_HEADER = struct.Struct("<12siiffi")
_MDD_HEADER = struct.Struct(">ii")


def _read_bytes(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(f"unreadable ({e.strerror or e})", path=path) from None
    if not data:
        raise InputError("empty file", path=path)
    return data


def _pc2_header(data: bytes, path: Path) -> tuple[int, int]:
    if len(data) < _PC2_HEADER.size:
        raise InputError(f"too short for a PC2 header ({len(data)} bytes)", path=path)
    magic, _version, points, _start, _rate, samples = _PC2_HEADER.unpack_from(data)
    if magic != PC2_MAGIC:
        raise InputError(f"not a PC2 point cache (magic {magic!r})", path=path)
    expected = _PC2_HEADER.size + samples * points * 12
    if points <= 0 or samples < 0 or len(data) != expected:
        raise InputError(
            f"PC2 header says {samples} frames x {points} points ({expected} bytes), "
            f"file has {len(data)} bytes (truncated or corrupt)",
            path=path,
        )
    return samples, points


def _mdd_layout(data: bytes, path: Path) -> tuple[int, int, int]:
    """(frames, points, byte offset of the first kept frame)."""
    if len(data) < _MDD_HEADER.size:
        raise InputError(f"too short for an MDD header ({len(data)} bytes)", path=path)
    frames, points = _MDD_HEADER.unpack_from(data)
    if frames < 0 or points <= 0 or frames > 10_000_000 or points > 100_000_000:
        raise InputError(f"not an MDD point cache (header {frames} frames, {points} points)",
                         path=path)
    body = _MDD_HEADER.size + 4 * frames
    exact = body + frames * points * 12
    if len(data) == exact:
        return frames, points, body
    if len(data) == exact + points * 12:  # Blender's leading rest frame
        return frames, points, body + points * 12
    raise InputError(
        f"MDD header says {frames} frames x {points} points ({exact} bytes), file has "
        f"{len(data)} bytes (truncated or corrupt)",
        path=path,
    )


def probe_pointcache(path: Path) -> int:
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(_PC2_HEADER.size)
    if path.suffix.lower() == ".pc2":
        return _PC2_HEADER.unpack_from(head)[5] if len(head) >= _PC2_HEADER.size else 0
    return _MDD_HEADER.unpack_from(head)[0] if len(head) >= _MDD_HEADER.size else 0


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
    path = Path(path)
    data = _read_bytes(path)
    samples, points = _pc2_header(data, path)
    v = np.frombuffer(data, "<f4", offset=_PC2_HEADER.size).reshape(samples, points, 3)
    return _with_template(v.astype(np.float32), path, template, None, progress)


def read_mdd(path: Path, template: Path | None = None, progress: Progress = no_progress
             ) -> RawSequence:
    path = Path(path)
    data = _read_bytes(path)
    frames, points, offset = _mdd_layout(data, path)
    times = np.frombuffer(data, ">f4", count=frames, offset=_MDD_HEADER.size).astype(np.float64)
    v = np.frombuffer(data, ">f4", count=frames * points * 3, offset=offset)
    fps = None
    dt = np.diff(times)
    if len(dt) and np.all(dt > 0) and np.allclose(dt, dt[0], rtol=1e-3):
        fps = float(round(1.0 / float(dt.mean()), 3))
    return _with_template(v.reshape(frames, points, 3).astype(np.float32), path, template, fps,
                          progress)


def write_pc2(path: Path, vertices: np.ndarray, *, fps: float = 30.0) -> None:
    v = np.ascontiguousarray(vertices, dtype="<f4")
    with atomic_file(path, "wb") as fh:
        fh.write(_PC2_HEADER.pack(PC2_MAGIC, 1, v.shape[1], 0.0, 1.0, v.shape[0]))
        fh.write(v.tobytes())


def write_mdd(path: Path, vertices: np.ndarray, *, fps: float = 30.0) -> None:
    v = np.ascontiguousarray(vertices, dtype=">f4")
    times = (np.arange(v.shape[0]) / float(fps)).astype(">f4")
    with atomic_file(path, "wb") as fh:
        fh.write(_MDD_HEADER.pack(v.shape[0], v.shape[1]))
        fh.write(times.tobytes())
        fh.write(v.tobytes())
