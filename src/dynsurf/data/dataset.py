"""The on-disk Dataset: one character's topology, many captured motions.

Layout (format version 1)::

    DATASET/
      dataset.json                       metadata, see DatasetMeta
      faces.npy                          (F, 3) int32, shared by every sequence
      sequences/<name>/vertices.npy      (T, N, 3) float32, centred (root removed)
      sequences/<name>/root.npy          (T, 3) float32, the translation centring removed

Vertices are memory-mapped on read, so a dataset far larger than RAM can be opened. Every
write is atomic: a new dataset is built under a temporary name and renamed into place; an
appended sequence is complete on disk before `dataset.json` (rewritten atomically) lists it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.artifacts import DATASET
from dynsurf.atomic import DIR_MODE, atomic_dir, atomic_write_json, prepare_output, replaceable
from dynsurf.errors import (
    FormatError,
    InputError,
    OutputError,
    TopologyMismatchError,
    UnknownNameError,
)
from dynsurf.identity import hash_files
from dynsurf.locking import writer_lock
from dynsurf.manifest import (
    FPS,
    UNITS,
    UP_AXIS,
    Anything,
    Bool,
    DictOf,
    Int,
    JsonObject,
    ListOf,
    Name,
    Obj,
    Str,
    check_tree,
    contained,
    load_npy,
    read_manifest,
)
from dynsurf.values import CAPTURE_FPS, check_units, check_up_axis
from dynsurf.values import check_motion_name as check_motion_name  # the importers' entry

FORMAT_NAME = DATASET.format
FORMAT_VERSION = DATASET.version
#: what `overwrite` may replace: only another dataset (or an empty directory)
KIND = replaceable(DATASET)
#: what `extend` replaces: the dataset itself (its linked copy carries any other files along)
_SELF = replaceable(DATASET, with_payload=False)

#: every dataset.json field, checked on open (dynsurf.manifest): names become folder names
SCHEMA = Obj(
    required={
        "name": Str(max_len=1000),
        "fps": FPS,
        "num_vertices": Int(lo=1),
        "num_faces": Int(lo=1),
        "topology_hash": Str(max_len=200),
        "sequences": ListOf(Obj(
            required={"name": Name, "frames": Int(lo=2)},
            optional={"source": Str(), "centred": Bool, "root": Str(max_len=200),
                      "extra": DictOf()},
            closed=True,
        ), unique="name"),
    },
    optional={
        "units": UNITS,
        "up_axis": UP_AXIS,
        "warnings": ListOf(Str()),
        "extra": DictOf(Anything),
    },
)


def topology_hash(faces: np.ndarray, num_vertices: int) -> str:
    """Identity of a mesh connectivity: same hash ⇔ same vertex count and same triangles.

    `faces` `(F, 3)` integer vertex indices; 16 hex digits."""
    f = np.ascontiguousarray(np.asarray(faces, dtype=np.int32))
    h = hashlib.sha256()
    h.update(np.int64(num_vertices).tobytes())
    h.update(f.tobytes())
    return h.hexdigest()[:16]


@dataclass
class MotionMeta:
    name: str
    frames: int
    source: str = ""
    centred: bool = True
    root: str = "centroid"  # "centroid", "vertices", or "none" (--no-centre)
    extra: JsonObject = field(default_factory=dict)


@dataclass
class DatasetMeta:
    name: str
    fps: float
    num_vertices: int
    num_faces: int
    topology_hash: str
    units: str = "m"
    up_axis: str = "y"
    motions: list[MotionMeta] = field(default_factory=list)  # on disk: "sequences"
    warnings: list[str] = field(default_factory=list)
    extra: JsonObject = field(default_factory=dict)

    def to_json(self) -> JsonObject:
        """dataset.json's fields; the motions are stored under their historical key
        `sequences` (file format unchanged, docs/formats.md)."""
        d = {("sequences" if k == "motions" else k): v for k, v in asdict(self).items()}
        return {"format": FORMAT_NAME, "version": FORMAT_VERSION, **d}

    @classmethod
    def from_json(cls, d: Mapping[str, Any], path: Path) -> DatasetMeta:
        """From a manifest whose format and version `read_manifest` already checked."""
        try:
            seqs = [MotionMeta(**s) for s in d["sequences"]]
            return cls(
                name=d["name"],
                fps=float(d["fps"]),
                num_vertices=int(d["num_vertices"]),
                num_faces=int(d["num_faces"]),
                topology_hash=d["topology_hash"],
                units=d.get("units", "m"),
                up_axis=d.get("up_axis", "y"),
                motions=seqs,
                warnings=list(d.get("warnings", [])),
                extra=dict(d.get("extra", {})),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise FormatError(f"{path}: malformed dataset.json ({e})") from e


@dataclass
class Motion:
    """One captured motion: centred vertices (memory-mapped) and the root trajectory."""

    meta: MotionMeta
    vertices: np.ndarray  # (T, N, 3) float32, centred
    root: np.ndarray  # (T, 3) float32

    @property
    def name(self) -> str:
        return self.meta.name

    def __len__(self) -> int:
        return int(self.vertices.shape[0])

    def captured(self) -> np.ndarray:
        """Vertices as captured `(T, N, 3)` float32: the root trajectory re-applied."""
        return np.asarray(self.vertices, dtype=np.float32) + self.root[:, None, :]


def _validate_arrays(faces: np.ndarray, vertices: np.ndarray, root: np.ndarray, name: str) -> None:
    if vertices.ndim != 3 or vertices.shape[2] != 3:
        raise InputError(f"motion {name!r}: vertices must be (T, N, 3), got {vertices.shape}")
    if root.shape != (vertices.shape[0], 3):
        raise InputError(
            f"motion {name!r}: root must be ({vertices.shape[0]}, 3), got {root.shape}"
        )
    if vertices.shape[0] < 2:
        raise InputError(f"motion {name!r}: needs at least 2 frames, has {vertices.shape[0]}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"faces must be (F, 3), got {faces.shape}")


def _first_non_finite(a: np.ndarray, block: int = 256) -> int | None:
    """First frame of `a` `(T, ...)` holding NaN or an infinite value (None: all finite),
    read `block` frames at a time, so that neither a memory map nor a mask of the whole
    array is brought into memory."""
    for start in range(0, len(a), block):
        chunk = np.asarray(a[start : start + block]).reshape(min(block, len(a) - start), -1)
        bad = ~np.isfinite(chunk).all(axis=1)
        if bad.any():
            return start + int(np.argmax(bad))
    return None


def _check_finite(path: Path, name: str, a: np.ndarray, block: int = 256) -> None:
    """FormatError naming `path` and the first frame of `a` (frames first) holding NaN or
    an infinite value; read in blocks of frames, so a memory-mapped array stays mapped."""
    t = _first_non_finite(a, block)
    if t is not None:
        raise FormatError(f"{path}, frame {t}: motion {name!r} holds NaN or infinite values")


class Dataset:
    """An opened dataset directory. Use `Dataset.open` or `Dataset.build`."""

    def __init__(self, path: Path, meta: DatasetMeta, faces: np.ndarray):
        self.path = path
        self.meta = meta
        self.faces = faces
        self._finite: set[str] = set()  # motions whose arrays were checked finite

    # ----------------------------------------------------------------- reading
    @classmethod
    def open(cls, path: str | Path) -> Dataset:
        path = Path(path)
        jpath = path / DATASET.manifest
        d = read_manifest(path, DATASET, schema=SCHEMA)
        meta = DatasetMeta.from_json(d, jpath)
        fpath = contained(path, "faces.npy")
        faces = load_npy(fpath)
        if faces.shape != (meta.num_faces, 3) or faces.dtype.kind not in "iu":
            raise FormatError(f"{fpath}: shape {faces.shape} != ({meta.num_faces}, 3)")
        if faces.size and (int(faces.min()) < 0 or int(faces.max()) >= meta.num_vertices):
            raise FormatError(f"{fpath}: vertex indices outside 0..{meta.num_vertices - 1}")
        if topology_hash(faces, meta.num_vertices) != meta.topology_hash:
            raise FormatError(f"{fpath}: faces do not match the topology hash in dataset.json")
        return cls(path, meta, faces)

    @property
    def name(self) -> str:
        return self.meta.name

    @property
    def fps(self) -> float:
        return self.meta.fps

    @property
    def num_vertices(self) -> int:
        return self.meta.num_vertices

    def content_hash(self) -> str:
        """Identity of the data (manifest + every motion's vertices; reads them all once): a
        graph built from the dataset records it as its `source`, a model as
        `dataset.content_hash`, and `bundle` compares the two."""
        return hash_files([self.path / "dataset.json"] + [
            self.path / "sequences" / n / "vertices.npy" for n in self.motion_names])

    @property
    def topology_hash(self) -> str:
        return self.meta.topology_hash

    @property
    def motion_names(self) -> list[str]:
        return [s.name for s in self.meta.motions]

    def __len__(self) -> int:
        return len(self.meta.motions)

    def __iter__(self) -> Iterator[Motion]:
        for n in self.motion_names:
            yield self.motion(n)

    def _seq_dir(self, name: str) -> Path:
        return self.path / "sequences" / name

    def motion_meta(self, name: str) -> MotionMeta:
        for s in self.meta.motions:
            if s.name == name:
                return s
        raise UnknownNameError(
            f"no motion {name!r} (it has: {', '.join(self.motion_names)})", path=self.path
        )

    def motion(self, name: str, *, mmap: bool = True) -> Motion:
        meta = self.motion_meta(name)
        d = self._seq_dir(name)
        v = load_npy(contained(self.path, f"sequences/{name}/vertices.npy"), mmap=mmap)
        r = load_npy(contained(self.path, f"sequences/{name}/root.npy"))
        if v.dtype != np.float32 or r.dtype.kind != "f":
            raise FormatError(f"{d}: motion {name!r} is not float32 ({v.dtype}/{r.dtype})")
        if v.shape != (meta.frames, self.num_vertices, 3) or r.shape != (meta.frames, 3):
            raise FormatError(
                f"{d}: motion {name!r} has shape {v.shape}/{r.shape}, dataset.json says "
                f"({meta.frames}, {self.num_vertices}, 3)"
            )
        if name not in self._finite:  # once per opened dataset: a pass over the frames
            _check_finite(d / "root.npy", name, r)
            _check_finite(d / "vertices.npy", name, v)
            self._finite.add(name)
        return Motion(meta, v, r)

    @property
    def total_frames(self) -> int:
        return sum(s.frames for s in self.meta.motions)

    def frame_offsets(self) -> dict[str, int]:
        """Index of each motion's first frame when all motions are concatenated in order."""
        out, o = {}, 0
        for s in self.meta.motions:
            out[s.name] = o
            o += s.frames
        return out

    def size_on_disk(self) -> int:
        return sum(p.stat().st_size for p in self.path.rglob("*") if p.is_file())

    # ----------------------------------------------------------------- writing
    @classmethod
    @contextmanager
    def build(
        cls,
        path: str | Path,
        faces: np.ndarray,
        num_vertices: int,
        *,
        name: str | None = None,
        fps: float = 30.0,
        units: str = "m",
        up_axis: str = "y",
        overwrite: bool = False,
        extra: JsonObject | None = None,
    ) -> Iterator[Dataset]:
        """Create a new dataset atomically: it appears at `path` only if the block succeeds.

        `faces` `(F, 3)` integer vertex indices of the one mesh every motion shares."""
        path = Path(path)
        fps = CAPTURE_FPS.check(fps, "fps")
        up_axis = check_up_axis(up_axis)
        units = check_units(units)
        prepare_output(path, overwrite=overwrite, kind=KIND)
        faces = np.ascontiguousarray(np.asarray(faces, dtype=np.int32))
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise InputError(f"faces must be (F, 3), got {faces.shape}")
        meta = DatasetMeta(
            name=name or path.name,
            fps=float(fps),
            num_vertices=int(num_vertices),
            num_faces=int(faces.shape[0]),
            topology_hash=topology_hash(faces, num_vertices),
            units=units,
            up_axis=up_axis,
            extra=dict(extra or {}),
        )
        with atomic_dir(path, overwrite=overwrite, kind=KIND) as tmp:
            np.save(tmp / "faces.npy", faces)
            ds = cls(tmp, meta, faces)
            ds._write_meta()
            yield ds
            ds._write_meta()
        ds.path = path

    @classmethod
    @contextmanager
    def extend(cls, path: str | Path) -> Iterator[Dataset]:
        """Change an existing dataset atomically (e.g. append motions).

        The block works on a hard-linked copy (no data is copied; new arrays are new files, and
        dataset.json is replaced, never edited in place), which replaces the original only if
        the block succeeds: on any error the dataset at `path` is left byte-identical.

        The whole read-modify-write holds the dataset's writer lock (`dynsurf.locking`): a
        concurrent writer waits, and then extends the dataset this one wrote."""
        path = Path(path)
        cls.open(path)  # refuse a missing or corrupt dataset before doing anything
        if path.is_symlink():  # the new version replaces `path`: it would replace the link
            raise OutputError("cannot be changed through a symbolic link (the new version "
                              "would replace the link): give the dataset's own directory, "
                              f"{os.path.realpath(path)}", path=path)
        check_tree(path)  # no symbolic link: the linked copy below must not reach outside
        with writer_lock(path):
            cls.open(path)  # as it is now, after any writer we waited for
            with atomic_dir(path, overwrite=True, kind=_SELF) as tmp:
                _link_tree(path, tmp)
                ds = cls.open(tmp)
                yield ds
                ds._write_meta()
        ds.path = path

    def _write_meta(self) -> None:
        atomic_write_json(self.path / "dataset.json", self.meta.to_json())

    def check_topology(self, faces: np.ndarray, num_vertices: int, *, source: str = "") -> None:
        """Refuse data whose connectivity (`faces` `(F, 3)`, `num_vertices`) differs from this
        dataset's."""
        src = f"{source}: " if source else ""
        if num_vertices != self.num_vertices:
            raise TopologyMismatchError(
                f"{src}has {num_vertices} vertices, dataset {self.name!r} has {self.num_vertices}"
            )
        if topology_hash(faces, num_vertices) != self.topology_hash:
            raise TopologyMismatchError(
                f"{src}face connectivity differs from dataset {self.name!r} "
                f"(topology {topology_hash(faces, num_vertices)} != {self.topology_hash})"
            )

    def append_motion(
        self,
        name: str,
        vertices: np.ndarray,
        root: np.ndarray | None = None,
        *,
        faces: np.ndarray | None = None,
        source: str = "",
        centred: bool = True,
        root_mode: str = "centroid",
        extra: JsonObject | None = None,
        replace: bool = False,
    ) -> MotionMeta:
        """Add one motion: the arrays land on disk before dataset.json lists them.

        `vertices` `(T, N, 3)` are stored as given, float32 (already centred by the caller);
        `root` `(T, 3)` defaults to zeros. Pass `faces` `(F, 3)` to have the connectivity
        checked against the dataset's."""
        check_motion_name(name)
        if name in self.motion_names and not replace:
            raise InputError(f"dataset {self.name!r} already has a motion named {name!r}")
        vertices = np.ascontiguousarray(np.asarray(vertices, dtype=np.float32))
        if root is None:
            root = np.zeros((vertices.shape[0], 3), np.float32)
        root = np.ascontiguousarray(np.asarray(root, dtype=np.float32))
        _validate_arrays(self.faces, vertices, root, name)
        if vertices.shape[1] != self.num_vertices:
            raise TopologyMismatchError(
                f"motion {name!r} has {vertices.shape[1]} vertices, "
                f"dataset {self.name!r} has {self.num_vertices}"
            )
        if faces is not None:
            self.check_topology(faces, vertices.shape[1], source=f"motion {name!r}")
        t = _first_non_finite(vertices)  # in blocks: no (T, N, 3) mask of a long motion
        if t is not None:
            raise InputError(f"motion {name!r} has NaN/Inf coordinates", frame=t)
        seqs = self.path / "sequences"
        seqs.mkdir(exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=".tmp", dir=seqs))
        os.chmod(tmp, DIR_MODE)
        try:
            np.save(tmp / "vertices.npy", vertices)
            np.save(tmp / "root.npy", root)
            final = seqs / name
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        sm = MotionMeta(
            name=name,
            frames=int(vertices.shape[0]),
            source=source,
            centred=centred,
            root=root_mode,
            extra=dict(extra or {}),
        )
        self.meta.motions = [s for s in self.meta.motions if s.name != name] + [sm]
        self._write_meta()
        return sm

    # ----------------------------------------------------------------- summary
    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned box of the captured (root re-applied) positions over all frames:
        corners `lo`, `hi`, each `(3,)` float64."""
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for seq in self:
            for a in range(0, len(seq), 256):
                block = np.asarray(seq.vertices[a : a + 256]) + seq.root[a : a + 256, None]
                lo = np.minimum(lo, block.min(axis=(0, 1)))
                hi = np.maximum(hi, block.max(axis=(0, 1)))
        return lo, hi

    def info(self) -> JsonObject:
        """Summary used by `dynsurf info --json` (schema in docs/formats.md)."""
        lo, hi = self.bounding_box()
        return {
            "kind": "dataset",
            "path": str(self.path),
            "format_version": FORMAT_VERSION,
            "name": self.name,
            "fps": self.fps,
            "units": self.meta.units,
            "up_axis": self.meta.up_axis,
            "topology_hash": self.topology_hash,
            "vertices": self.num_vertices,
            "faces": int(self.faces.shape[0]),
            "frames": self.total_frames,
            "seconds": self.total_frames / self.fps,
            "sequences": [
                {"name": s.name, "frames": s.frames, "seconds": s.frames / self.fps,
                 "offset": off, "source": s.source, "centred": s.centred, "root": s.root}
                for s, off in zip(self.meta.motions, self.frame_offsets().values(),
                                  strict=True)
            ],
            "bbox_min": lo.tolist(),
            "bbox_max": hi.tolist(),
            "bbox_diagonal": float(np.linalg.norm(hi - lo)),
            "size_bytes": self.size_on_disk(),
            "warnings": list(self.meta.warnings),
        }


def _link_tree(src: Path, dst: Path) -> None:
    """Recreate `src` under `dst` with hard links (copies where links are impossible),
    skipping hidden leftovers of interrupted writes."""
    for p in sorted(src.rglob("*")):
        rel = p.relative_to(src)
        if any(part.startswith(".") for part in rel.parts):
            continue
        target = dst / rel
        if p.is_dir():
            target.mkdir(parents=True, exist_ok=True)
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(p, target)
        except OSError:
            shutil.copy2(p, target)


def describe(path: str | Path) -> JsonObject:
    """`dynsurf info` for a dataset directory."""
    return Dataset.open(path).info()
