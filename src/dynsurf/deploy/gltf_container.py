"""A minimal glTF 2.0 writer: binary buffer, buffer views, accessors, and the GLB / .gltf+.bin
containers (spec sections 3.6 and 4). The scene graph itself (nodes, meshes, skins,
animations) is plain JSON built by `dynsurf.deploy.glb`; this module only lays out bytes with
the alignment rules the Khronos validator checks."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import stat
import struct
from pathlib import Path
from typing import Any
from urllib.parse import quote, unquote

import numpy as np

from dynsurf.atomic import atomic_write_bytes, file_kind, recheck_output
from dynsurf.errors import UnsafeOverwriteError
from dynsurf.locking import writer_lock

#: glTF componentType codes
BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963

_COMPONENT = {
    np.dtype(np.int8): BYTE, np.dtype(np.uint8): UNSIGNED_BYTE, np.dtype(np.int16): SHORT,
    np.dtype(np.uint16): UNSIGNED_SHORT, np.dtype(np.uint32): UNSIGNED_INT,
    np.dtype(np.float32): FLOAT,
}
_TYPE = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


def index_dtype(num_vertices: int) -> type[np.unsignedinteger]:
    """Triangle index type for `num_vertices`: uint16 only while every index is below 0xFFFF,
    which glTF forbids and WebGL 2 always treats as a primitive restart (so from 65,536
    vertices, uint32). The GLB and the web page's assets both use it."""
    return np.uint16 if num_vertices < 0xFFFF + 1 else np.uint32


def _pad(n: int, align: int = 4) -> int:
    return (-n) % align


class GltfBuilder:
    """Accumulates one binary buffer and the JSON document that indexes it."""

    def __init__(self) -> None:
        self._chunks: list[bytes] = []
        self._size = 0
        self.doc: dict[str, Any] = {
            "asset": {"version": "2.0"},
            "buffers": [],
            "bufferViews": [],
            "accessors": [],
        }

    # ------------------------------------------------------------------ bytes
    def buffer_view(self, data: bytes, *, target: int | None = None,
                    stride: int | None = None) -> int:
        """Append `data` (4-byte aligned) as a new buffer view; returns its index."""
        pad = _pad(self._size)
        if pad:
            self._chunks.append(b"\0" * pad)
            self._size += pad
        view: dict[str, Any] = {"buffer": 0, "byteOffset": self._size, "byteLength": len(data)}
        if stride is not None:
            view["byteStride"] = stride
        if target is not None:
            view["target"] = target
        self._chunks.append(data)
        self._size += len(data)
        self.doc["bufferViews"].append(view)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, array: np.ndarray, *, target: int | None = None, normalized: bool = False,
                 minmax: bool = False, view: int | None = None, byte_offset: int = 0) -> int:
        """A new accessor over `array` (`(count,)` or `(count, n)`); a new buffer view unless
        `view` is given. Vertex attributes whose elements are not a multiple of 4 bytes are
        padded to a 4-byte stride, as the spec requires."""
        a = np.ascontiguousarray(array)
        if a.dtype not in _COMPONENT:
            raise TypeError(f"glTF has no component type for {a.dtype}")
        count = a.shape[0]
        ncomp = 1 if a.ndim == 1 else int(np.prod(a.shape[1:]))
        flat = a.reshape(count, ncomp)
        acc: dict[str, Any] = {
            "componentType": _COMPONENT[a.dtype], "count": int(count), "type": _TYPE[ncomp],
        }
        if normalized:
            acc["normalized"] = True
        if view is None:
            elem = ncomp * a.dtype.itemsize
            stride = None
            data = flat.tobytes()
            if target == ARRAY_BUFFER and elem % 4:
                stride = elem + _pad(elem)
                padded = np.zeros((count, stride), np.uint8)
                padded[:, :elem] = flat.view(np.uint8).reshape(count, elem)
                data = padded.tobytes()
            view = self.buffer_view(data, target=target, stride=stride)
        acc["bufferView"] = view
        if byte_offset:
            acc["byteOffset"] = int(byte_offset)
        if minmax:
            lo, hi = flat.min(axis=0), flat.max(axis=0)
            cast = float if a.dtype == np.float32 else int
            acc["min"] = [cast(x) for x in lo]
            acc["max"] = [cast(x) for x in hi]
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def packed_accessors(self, arrays: list[np.ndarray], *, minmax: bool = False) -> list[int]:
        """Several float32 accessors sharing one buffer view (animation outputs of a clip):
        `arrays` of any shapes, e.g. `(T, 4)` rotations and `(T, 3)` translations; their
        accessor indices in order."""
        blobs, offsets, off = [], [], 0
        for a in arrays:
            b = np.ascontiguousarray(a, np.float32).tobytes()
            offsets.append(off)
            blobs.append(b)
            off += len(b)
        view = self.buffer_view(b"".join(blobs))
        return [self.accessor(np.asarray(a, np.float32), view=view, byte_offset=o, minmax=minmax)
                for a, o in zip(arrays, offsets, strict=True)]

    @property
    def binary(self) -> bytes:
        return b"".join(self._chunks)

    # ------------------------------------------------------------------ containers
    def _json(self, uri: str | None) -> dict[str, Any]:
        doc = dict(self.doc)
        buf: dict[str, Any] = {"byteLength": self._size}
        if uri is not None:
            buf["uri"] = uri
        doc["buffers"] = [buf]
        return {k: v for k, v in doc.items() if v not in ([], {})}

    def glb_bytes(self) -> bytes:
        body = json.dumps(self._json(None), separators=(",", ":")).encode()
        body += b" " * _pad(len(body))
        binary = self.binary + b"\0" * _pad(self._size)
        total = 12 + 8 + len(body) + 8 + len(binary)
        return b"".join([
            struct.pack("<4sII", b"glTF", 2, total),
            struct.pack("<I4s", len(body), b"JSON"), body,
            struct.pack("<I4s", len(binary), b"BIN\0"), binary,
        ])

    def write_glb(self, path: Path, *, overwrite: bool = False) -> list[Path]:
        """The GLB at `path`, atomically; an existing file there is refused unless
        `overwrite` (also one another process wrote while this one worked)."""
        atomic_write_bytes(path, self.glb_bytes(), overwrite=overwrite, kind=GLTF_FILE)
        return [path]

    def write_gltf(self, path: Path, *, overwrite: bool = False) -> list[Path]:
        """`path` (.gltf JSON) plus its binary buffer beside it, as a pair that after any
        interruption (Ctrl-C, `kill -9`, a power cut) is the old pair or the new one, never the
        old JSON over a new buffer: the buffer goes under a new, content-derived name
        (`gltf_buffer_name`) that only the new JSON references, the JSON is committed last (one
        rename), and only then is the buffer the old JSON referenced removed -- if it is ours
        (`_our_buffer`, or `_legacy_buffers` for a .gltf written before buffers were named by
        their bytes). Buffers that an interrupted export left are removed the same way.
        Returns `[path, buffer]`."""
        binary = self.binary
        bin_path = path.with_name(gltf_buffer_name(path.name, binary))
        with writer_lock(path):  # one writer of this folder: the pair and the clean-up
            recheck_output(path, overwrite, GLTF_FILE)  # written meanwhile by another writer?
            if os.path.lexists(bin_path) and not (bin_path.is_file()
                                                  and not bin_path.is_symlink()):
                raise UnsafeOverwriteError("refusing to replace it: it is not a regular file; "
                                           "nothing was deleted", path=bin_path)
            if not _our_buffer(bin_path, path.name):  # else: these very bytes are there
                atomic_write_bytes(bin_path, binary)
            # the buffer's uri is a relative URI reference (RFC 3986): a name with a space,
            # '#' or '%' is percent-encoded, or engines fetch another file (and the validator
            # warns)
            text = json.dumps(self._json(quote(bin_path.name)), indent=1).encode()
            legacy = _legacy_buffers(path)  # read before the commit replaces the old JSON
            atomic_write_bytes(path, text + b"\n")  # the commit: old pair -> new pair
            for old in _buffers_beside(path):  # the replaced pair's, an interrupted write's
                if old != bin_path and _our_buffer(old, path.name):
                    with contextlib.suppress(FileNotFoundError):
                        old.unlink()
            for old in legacy:  # the replaced pair's, from a writer before the pair fix
                if old != bin_path and _legacy_unchanged(old, legacy[old]):
                    with contextlib.suppress(FileNotFoundError):
                        old.unlink()
        return [path, bin_path]


#: what an export may replace: a regular file (never a folder or a link)
GLTF_FILE = file_kind("glTF file")

#: digits of the buffer's SHA-256 in its name: 64 bits, no accidental clash
_DIGEST_CHARS = 16


def gltf_buffer_name(gltf_name: str, binary: bytes) -> str:
    """The buffer file of the .gltf `gltf_name` holding `binary`: `<gltf_name>.<hash>.bin`,
    the hash the first 16 hex digits of its SHA-256. A new buffer never takes the name of
    the one a committed .gltf references, and the full JSON name keeps `a.gltf`'s buffers
    apart from `a.json`'s."""
    return f"{gltf_name}.{hashlib.sha256(binary).hexdigest()[:_DIGEST_CHARS]}.bin"


def _buffer_pattern(gltf_name: str) -> re.Pattern[str]:
    return re.compile(rf"{re.escape(gltf_name)}\.([0-9a-f]{{{_DIGEST_CHARS}}})\.bin")


def _buffers_beside(path: Path) -> list[Path]:
    """Files beside the .gltf `path` named as its buffers (`gltf_buffer_name`)."""
    pat = _buffer_pattern(path.name)
    try:
        names = os.listdir(path.parent)
    except OSError:
        return []
    return sorted(path.parent / n for n in names if pat.fullmatch(n))


#: the largest .gltf JSON read to find the buffers an old export referenced (ours are a few
#: kB: the arrays live in the buffer)
_MAX_OLD_JSON = 16 << 20


def _legacy_buffers(path: Path) -> dict[Path, os.stat_result]:
    """The buffers of the .gltf at `path` that dynsurf wrote before buffers were named by
    their bytes, provably ours, with their `stat` now: the old .gltf is a regular file
    (not a link) whose JSON says `"generator": "dynsurf"` and has one buffer, whose uri
    names `<stem>.bin` in the same folder (as that writer named it), a regular file, not a
    link, with one hard link and exactly the byte length that JSON records. Anything else
    -- a user's `x.bin` no dynsurf .gltf references, a link, a file of another size -- is
    never listed, so never removed."""
    try:
        st = os.lstat(path)
        if not os.path.isfile(path) or os.path.islink(path) or st.st_size > _MAX_OLD_JSON:
            return {}
        doc = json.loads(path.read_bytes())
        buffers = doc["buffers"]
        if doc["asset"]["generator"] != "dynsurf" or len(buffers) != 1:
            return {}
        uri, length = buffers[0]["uri"], buffers[0]["byteLength"]
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return {}
    if not isinstance(uri, str) or not isinstance(length, int) or isinstance(length, bool):
        return {}
    if unquote(uri) != path.with_suffix(".bin").name or path.suffix == ".bin":
        return {}
    old = path.with_suffix(".bin")
    try:
        ost = os.lstat(old)
    except OSError:
        return {}
    if not stat.S_ISREG(ost.st_mode) or ost.st_nlink != 1 or ost.st_size != length:
        return {}
    return {old: ost}


def _legacy_unchanged(p: Path, before: os.stat_result) -> bool:
    """Whether `p` is still the file `_legacy_buffers` found (same inode, size, mtime)."""
    try:
        st = os.lstat(p)
    except OSError:
        return False
    return (stat.S_ISREG(st.st_mode) and (st.st_ino, st.st_dev, st.st_size, st.st_mtime_ns)
            == (before.st_ino, before.st_dev, before.st_size, before.st_mtime_ns))


def _our_buffer(p: Path, gltf_name: str) -> bool:
    """Whether `p` is a complete buffer this writer made for `gltf_name`: a regular file
    named `gltf_buffer_name(gltf_name, its bytes)`. Anything else beside the .gltf (a user's
    `x.bin`, a link, a file whose bytes do not match its name) is never removed or reused."""
    m = _buffer_pattern(gltf_name).fullmatch(p.name)
    if m is None or p.is_symlink() or not p.is_file():
        return False
    h = hashlib.sha256()
    try:
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    except OSError:
        return False
    return h.hexdigest()[:_DIGEST_CHARS] == m[1]
