"""NumPy `.npz`: `vertices (T, N, 3)`, `faces (F, 3)`, optional `frame_names (T,)`, `fps`.

The layout of the captures in ../shared/data. Written uncompressed, so round trips are exact."""

from __future__ import annotations

import os
import zipfile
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
from dynsurf.errors import InputError
from dynsurf.values import CAPTURE_FPS

# deflate cannot expand more than ~1032:1; a member claiming more is corrupt or hostile
_MAX_DEFLATE_RATIO = 1100


def _memory_bytes() -> int:
    """Physical memory of this machine (an upper bound on any array worth unpacking)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 1 << 40


def _open(path: Path) -> np.lib.npyio.NpzFile:
    try:
        if path.stat().st_size == 0:
            raise InputError("empty file", path=path)
        return np.load(path, allow_pickle=False)
    except InputError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise InputError(f"unreadable .npz ({e})", path=path) from None


def _header(z: np.lib.npyio.NpzFile, key: str, path: Path, file_size: int
            ) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of array `key` from its .npy header, checked against the bytes the
    archive really holds, so that nothing is allocated for a header that lies."""
    archive = z.zip
    if archive is None:  # np.load keeps it open until the NpzFile is closed
        raise InputError("unreadable .npz (archive closed)", path=path)
    try:
        info = archive.getinfo(f"{key}.npy")
        with archive.open(info) as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            else:
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            header_len = fh.tell()
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError, RuntimeError) as e:
        raise InputError(f"unreadable .npz array {key!r} ({e})", path=path) from None
    if dtype.hasobject:
        raise InputError(f"array {key!r} holds Python objects ({dtype}), which are not read",
                         path=path)
    need = int(np.prod(shape, dtype=object)) * dtype.itemsize + header_len
    stored = info.file_size
    plausible = (info.compress_size <= file_size
                 and stored <= _MAX_DEFLATE_RATIO * max(info.compress_size, 1) + 4096)
    if need > _memory_bytes():
        raise InputError(
            f"array {key!r} declares shape {tuple(shape)} of {dtype} ({need / 2**30:,.1f} GiB "
            f"unpacked), more than this machine's memory ({_memory_bytes() / 2**30:,.1f} GiB)",
            path=path)
    if need != stored or not plausible:
        raise InputError(
            f"array {key!r} declares shape {tuple(shape)} of {dtype} ({need:,} bytes) but the "
            f"archive holds {stored:,} bytes for it (truncated or corrupt)", path=path)
    return tuple(int(d) for d in shape), dtype


#: bytes of the stored array converted to float32 at a time (`_read_float32`)
_CONVERT_BYTES = 1 << 20


def _read_float32(z: np.lib.npyio.NpzFile, key: str, path: Path, shape: tuple[int, ...]
                  ) -> np.ndarray:
    """Array `key` (frames first, C order, shape checked by `_header`) read straight into one
    float32 array, a few frames at a time: a float64 capture is never held whole next to its
    float32 copy (three times the motion's float32 size before)."""
    archive = z.zip
    if archive is None:
        raise InputError("unreadable .npz (archive closed)", path=path)
    with archive.open(f"{key}.npy") as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            _, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        else:
            _, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        if fortran or not shape:  # rare layout: numpy's own reader, then one conversion
            return np.ascontiguousarray(z[key], dtype=np.float32)
        out = np.empty(shape, np.float32)
        per_frame = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
        step = max(1, _CONVERT_BYTES // max(per_frame, 1))
        for a in range(0, shape[0], step):
            n = min(step, shape[0] - a)
            buf = fh.read(n * per_frame)
            if len(buf) != n * per_frame:
                raise InputError(f"array {key!r} ends early (truncated or corrupt)",
                                 path=path, frame=a + len(buf) // max(per_frame, 1))
            out[a : a + n] = np.frombuffer(buf, dtype=dtype).reshape((n, *shape[1:]))
    return out


def probe_npz(path: Path) -> int:
    """Frame count without reading the vertices (reads the .npy header only)."""
    path = Path(path)
    with _open(path) as z:
        if "vertices" not in z.files:
            return 0
        shape, _ = _header(z, "vertices", path, path.stat().st_size)
        return shape[0] if shape else 0


def _fps(value: np.ndarray, path: Path) -> float:
    if value.size != 1 or value.dtype.kind not in "fiu":
        raise InputError(f"fps must be one number, got an array of shape {value.shape} "
                         f"({value.dtype})", path=path)
    return CAPTURE_FPS.check(float(value.reshape(())), "fps", path=path, error=InputError)


def read_npz(path: Path, template: Path | None = None, progress: Progress = no_progress
             ) -> RawSequence:
    """`vertices (T, N, 3)` as float32, `faces (F, 3)`, frame names and fps of one .npz
    (`template` is not used)."""
    path = Path(path)
    notes: list[str] = []
    with _open(path) as z:
        missing = [k for k in ("vertices", "faces") if k not in z.files]
        if missing:
            raise InputError(
                f"missing array(s) {', '.join(missing)} (has: {', '.join(z.files) or 'none'}); "
                "expected vertices (T, N, 3) and faces (F, 3)",
                path=path,
            )
        size = path.stat().st_size
        vshape, vtype = _header(z, "vertices", path, size)
        fshape, ftype = _header(z, "faces", path, size)
        if len(vshape) != 3 or vshape[2] != 3:
            raise InputError(f"vertices must be (T, N, 3), got {vshape}", path=path)
        if vtype.kind not in "fiu":
            raise InputError(f"vertices must be numbers, got {vtype}", path=path)
        if len(fshape) != 2 or fshape[1] != 3:
            raise InputError(f"faces must be (F, 3) triangles, got {fshape}", path=path)
        if ftype.kind not in "iu":
            raise InputError(f"faces must be integers, got {ftype}", path=path)
        extras = [k for k in ("frame_names", "fps") if k in z.files]
        for k in extras:
            _header(z, k, path, size)
        try:
            v = _read_float32(z, "vertices", path, vshape)
            f = z["faces"]
            names_arr = z["frame_names"] if "frame_names" in z.files else None
            fps = _fps(z["fps"], path) if "fps" in z.files else None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise InputError(f"unreadable .npz ({e})", path=path) from None
    names = None
    if names_arr is not None:
        if names_arr.ndim == 1 and len(names_arr) == len(v) and names_arr.dtype.kind in "US":
            names = [s.decode("utf-8", "replace") if isinstance(s, bytes) else str(s)
                     for s in names_arr.tolist()]
        else:
            notes.append(f"frame_names ignored: shape {names_arr.shape} of {names_arr.dtype}, "
                         f"expected ({len(v)},) strings")
    progress(len(v))
    return RawSequence(
        vertices=np.ascontiguousarray(v, dtype=np.float32),
        faces=f.astype(np.int64),
        source=path,
        frame_names=names or default_frame_names(len(v)),
        fps=fps,
        notes=notes,
    )


def write_npz(path: Path, vertices: np.ndarray, faces: np.ndarray, *, fps: float = 30.0,
              frame_names: list[str] | None = None) -> None:
    """Vertices `(T, N, 3)` as float32, faces `(F, 3)` as int32, `frame_names (T,)` and `fps`,
    uncompressed, written atomically."""
    names = np.asarray(frame_names or default_frame_names(len(vertices)))
    with atomic_file(path, "wb") as fh:
        np.savez(
            fh,
            vertices=np.ascontiguousarray(vertices, dtype=np.float32),
            faces=np.asarray(faces, dtype=np.int32),
            frame_names=names,
            fps=np.float64(fps),
        )


def _read(path: Path, opts: ReadOptions) -> RawSequence:
    return read_npz(path, opts.template, opts.progress)


def _write(path: Path, vertices: np.ndarray, faces: np.ndarray, opts: WriteOptions) -> None:
    write_npz(path, vertices, faces, fps=opts.fps, frame_names=opts.frame_names)


FORMATS = (Format("npz", (".npz",), ".npz", read=_read, probe=probe_npz, write=_write),)
