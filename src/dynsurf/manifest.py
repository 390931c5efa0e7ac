"""Reading the JSON manifest that heads every dynsurf artifact (dataset, model, graph,
character): one place decides what "not ours", "unreadable" and "wrong version" say, and a
small declarative checker (`Obj`, `ListOf`, `Int`, ...) that each artifact kind uses to check
every field's type and range when it is opened.

Artifacts are shared between people and machines, so a manifest is untrusted input: a
field that becomes a path (a motion or motion name, a payload file) must stay inside the
artifact's directory (`check_name`, `contained`), a number must be finite and in range (an
`fps` of 0, NaN or "30" is refused), and anything wrong is a `FormatError` naming the file
and the field, never another exception."""

from __future__ import annotations

import json
import math
import re
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from types import MappingProxyType
from typing import IO, Any, TypedDict

import numpy as np

from dynsurf.artifacts import ArtifactSpec
from dynsurf.errors import FormatError
from dynsurf.values import CAPTURE_FPS, MAX_UNITS_CHARS, UP_AXES, NumberSpec
from dynsurf.values import NAME_RE as NAME_RE  # re-exported: the schemas' name rule
from dynsurf.values import valid_name as valid_name
from dynsurf.version import __version__

#: largest manifest read (real ones are a few KB; refuse a multi-GB file before reading it)
MAX_MANIFEST_BYTES = 64 << 20
#: bound on counts (frames, vertices, ...): beyond this a shape check would overflow
MAX_COUNT = 2**31 - 1

#: a JSON object whose keys no schema fixes: a manifest as parsed, before its kind's typed
#: object is built from it; free-form fields (user extras, provenance, figures); and JSON
#: output being built (`dynsurf info`, reports, glTF documents). What a schema knows is typed
#: instead (the `Manifest` subclasses, TypedDicts, dataclasses)
JsonObject = dict[str, Any]


class SchemaError(Exception):
    """A manifest field failed its check (`where` is the field path, e.g. `motions[2].fps`)."""

    def __init__(self, where: str, problem: str):
        super().__init__(f"{where}: {problem}" if where else problem)


# ------------------------------------------------------------------ the declarative checker
Spec = Callable[[Any, str], None]


def _kind(v: Any) -> str:
    return "null" if v is None else type(v).__name__


@dataclass(frozen=True)
class Int:
    """An integer (not a bool) in [lo, hi]."""

    lo: int = 0
    hi: int = MAX_COUNT

    def __call__(self, v: Any, where: str) -> None:
        if isinstance(v, bool) or not isinstance(v, int):
            raise SchemaError(where, f"expected an integer, got {_kind(v)} {v!r:.40}")
        if not self.lo <= v <= self.hi:
            raise SchemaError(where, f"{v} is out of range {self.lo}..{self.hi}")


@dataclass(frozen=True)
class Num:
    """A finite number (int or float, not a bool); `positive` excludes 0 and negatives."""

    positive: bool = False
    lo: float = -math.inf
    hi: float = math.inf

    def __call__(self, v: Any, where: str) -> None:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise SchemaError(where, f"expected a number, got {_kind(v)} {v!r:.40}")
        if not math.isfinite(v):
            raise SchemaError(where, f"{v} is not finite")
        if self.positive and v <= 0:
            raise SchemaError(where, f"{v} must be positive")
        if not self.lo <= v <= self.hi:
            raise SchemaError(where, f"{v} is out of range {self.lo:g}..{self.hi:g}")


@dataclass(frozen=True)
class Value:
    """A value with its one spec (dynsurf.values): a manifest field refused as every other
    entry refuses it."""

    spec: NumberSpec

    def __call__(self, v: Any, where: str) -> None:
        if not self.spec.ok(v):
            raise SchemaError(where, f"must be {self.spec.wanted()}, got {_kind(v)} {v!r:.40}")


#: a capture frame rate (`values.CAPTURE_FPS`: an `fps` of 0, NaN, "30" or 1e9 is refused)
FPS = Value(CAPTURE_FPS)


@dataclass(frozen=True)
class Str:
    """A string; optionally one of `choices`, or matching `pattern`; at most `max_len`."""

    choices: tuple[str, ...] = ()
    pattern: re.Pattern[str] | None = None
    max_len: int = 100_000

    def __call__(self, v: Any, where: str) -> None:
        if not isinstance(v, str):
            raise SchemaError(where, f"expected a string, got {_kind(v)} {v!r:.40}")
        if self.choices and v not in self.choices:
            raise SchemaError(where, f"{v!r:.60} is not one of {', '.join(self.choices)}")
        if self.pattern is not None and not self.pattern.fullmatch(v):  # "$" would let "x\n" in
            raise SchemaError(where, f"{v!r:.60} is not a valid value")
        if len(v) > self.max_len:
            raise SchemaError(where, f"longer than {self.max_len} characters")


def Name(v: Any, where: str) -> None:  # noqa: N802  (a spec, used like the classes)
    """A motion name (`values.NAME_RE`): safe as a file name."""
    if not valid_name(v):
        raise SchemaError(where, f"{v!r:.60} is not a valid name (letters, digits, '_', '-', "
                                 "'.', starting with a letter or digit)")


#: an up axis ("x", "y", "z": `values.UP_AXES`)
UP_AXIS = Str(choices=UP_AXES)
#: a length unit as recorded
UNITS = Str(max_len=MAX_UNITS_CHARS)


def Bool(v: Any, where: str) -> None:  # noqa: N802
    if not isinstance(v, bool):
        raise SchemaError(where, f"expected true or false, got {_kind(v)} {v!r:.40}")


def Anything(v: Any, where: str) -> None:  # noqa: N802
    """Any JSON value (free-form provenance and statistics)."""


@dataclass(frozen=True)
class Nullable:
    spec: Spec

    def __call__(self, v: Any, where: str) -> None:
        if v is not None:
            self.spec(v, where)


@dataclass(frozen=True)
class ListOf:
    """A list of `item`s, `lo`..`hi` long; `unique` names a key of dict items (or "" for the
    items themselves) that must not repeat."""

    item: Spec
    lo: int = 0
    hi: int = MAX_COUNT
    unique: str | None = None

    def __call__(self, v: Any, where: str) -> None:
        if not isinstance(v, list):
            raise SchemaError(where, f"expected a list, got {_kind(v)}")
        if not self.lo <= len(v) <= self.hi:
            raise SchemaError(where, f"has {len(v)} entries, expected {self.lo}..{self.hi}")
        for i, x in enumerate(v):
            self.item(x, f"{where}[{i}]")
        if self.unique is not None:
            keys = [x if self.unique == "" else x[self.unique] for x in v]
            seen: set[Any] = set()
            for k in keys:
                if k in seen:
                    raise SchemaError(where, f"{k!r:.60} appears twice")
                seen.add(k)


@dataclass(frozen=True)
class DictOf:
    """A JSON object with arbitrary keys, each checked by `key`, each value by `value`."""

    value: Spec = Anything
    key: Spec | None = None

    def __call__(self, v: Any, where: str) -> None:
        if not isinstance(v, dict):
            raise SchemaError(where, f"expected an object, got {_kind(v)}")
        for k, x in v.items():
            if self.key is not None:
                self.key(k, f"{where} key")
            self.value(x, f"{where}[{k!r:.60}]")


@dataclass(frozen=True)
class Obj:
    """A JSON object with `required` and `optional` keys, each with its spec; other keys are
    allowed (newer writers may add some) unless `closed`."""

    required: Mapping[str, Spec] = field(default_factory=dict)
    optional: Mapping[str, Spec] = field(default_factory=dict)
    closed: bool = False

    def __call__(self, v: Any, where: str) -> None:
        if not isinstance(v, dict):
            raise SchemaError(where, f"expected an object, got {_kind(v)}")
        for k, spec in self.required.items():
            if k not in v:
                raise SchemaError(where, f"no {k!r}")
            spec(v[k], f"{where}.{k}" if where else k)
        for k, spec in self.optional.items():
            if k in v:
                spec(v[k], f"{where}.{k}" if where else k)
        if self.closed:
            extra = set(v) - set(self.required) - set(self.optional)
            if extra:
                raise SchemaError(where, f"unexpected key {sorted(extra)[0]!r:.60}")


def RelPath(v: Any, where: str) -> None:  # noqa: N802
    """A relative POSIX path inside the artifact: no absolute path, no `..`, no empty or
    hidden component, no backslash or NUL."""
    if not isinstance(v, str) or not v:
        raise SchemaError(where, f"expected a relative path, got {_kind(v)} {v!r:.40}")
    p = PurePosixPath(v)
    if (p.is_absolute() or "\\" in v or "\0" in v or v != p.as_posix()
            or any(part in ("", ".", "..") or part.startswith(".") for part in p.parts)
            or len(v) > 1000):
        raise SchemaError(where, f"{v!r:.80} is not a path inside the artifact")


def check(doc: Any, spec: Spec, jpath: Path) -> None:
    """Run `spec` over a parsed manifest; a failure is a FormatError naming file and field."""
    try:
        spec(doc, "")
    except SchemaError as e:
        raise FormatError(f"{jpath}: malformed {jpath.name}: {e}") from None


def check_offsets(items: Iterable[Mapping[str, Any]], where: str, jpath: Path) -> None:
    """`offset` of each entry is the sum of the frames before it (global node numbering)."""
    o = 0
    for i, m in enumerate(items):
        if m["offset"] != o:
            raise FormatError(f"{jpath}: malformed {jpath.name}: {where}[{i}].offset is "
                              f"{m['offset']}, expected {o} (the frames before it)")
        o += m["frames"]


# ------------------------------------------------------------------ paths inside an artifact
def contained(root: str | Path, rel: str | Path) -> Path:
    """`root/rel`, refused (FormatError) when it would leave `root`: an absolute path, `..`,
    or a symbolic link on the way (a shared artifact must never read outside itself)."""
    root = Path(root)
    relp = Path(rel)
    if relp.is_absolute() or ".." in relp.parts:
        raise FormatError(f"{root}: {str(rel)!r} is not a path inside the artifact")
    p = root
    for part in relp.parts:
        p = p / part
        if p.is_symlink():
            raise FormatError(f"{p}: a symbolic link inside the artifact (refused: it could "
                              "point outside)")
    return p


def check_tree(root: str | Path) -> list[str]:
    """Every regular file under `root` (relative POSIX paths, sorted); a symbolic link or a
    special file anywhere under it is refused."""
    root = Path(root)
    out = []
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            raise FormatError(f"{p}: a symbolic link inside the artifact (refused: it could "
                              "point outside)")
        if p.is_file():
            out.append(p.relative_to(root).as_posix())
        elif not p.is_dir():
            raise FormatError(f"{p}: not a regular file")
    return out


# ------------------------------------------------------------------ reading
def read_manifest(
    directory: str | Path,
    artifact: ArtifactSpec,
    *,
    required: Iterable[str] = (),
    schema: Spec | None = None,
) -> JsonObject:
    """The manifest of the `artifact` kind (dynsurf.artifacts) heading `directory`, parsed,
    with its `format` and `version` checked, then `schema`.

    Messages name the kind (`artifact.kind`); a version older than this dynsurf reads
    suggests `artifact.rebuild`, the command that makes a fresh one."""
    filename, fmt, version = artifact.manifest, artifact.format, artifact.version
    kind, rebuild = artifact.kind, artifact.rebuild
    directory = Path(directory)
    jpath = directory / filename
    if not jpath.is_file():
        raise FormatError(f"{directory}: not a dynsurf {kind} (no {filename})")
    contained(directory, filename)
    try:
        size = jpath.stat().st_size
        if size > MAX_MANIFEST_BYTES:
            raise FormatError(f"{jpath}: {size} bytes, too large for a {kind} manifest")
        d = json.loads(jpath.read_bytes().decode("utf-8"))
    except (OSError, ValueError, RecursionError) as e:  # JSONDecodeError, UnicodeDecodeError
        raise FormatError(f"{jpath}: unreadable ({type(e).__name__}: {e})") from e
    if not isinstance(d, dict) or d.get("format") != fmt:
        got = d.get("format") if isinstance(d, dict) else None
        raise FormatError(f"{jpath}: not a dynsurf {kind} (format={got!r:.60})")
    v = d.get("version")
    if v != version or isinstance(v, bool):
        wb = d.get("written_by")
        by = f" (written by {wb:.60})" if isinstance(wb, str) else ""
        hint = (
            "upgrade dynsurf to read it"
            if isinstance(v, int) and not isinstance(v, bool) and v > version
            else f"rebuild it with `{rebuild}`"
        )
        raise FormatError(
            f"{jpath}: {kind} format version {v!r:.40}{by} is not supported: this "
            f"dynsurf {__version__} reads version {version}; {hint}"
        )
    for key in required:
        if key not in d:
            raise FormatError(f"{jpath}: malformed {filename} (no {key!r})")
    if schema is not None:
        check(d, schema, jpath)
    return d


# ------------------------------------------------------------------ typed manifests
@dataclass(frozen=True)
class MotionEntry:
    """One motion as a manifest lists it: its name, frame count and first global frame (the
    sum of the frames before it: node numbering in a graph, frame order in a model)."""

    name: str
    frames: int
    offset: int


def motion_entries(items: Iterable[Mapping[str, Any]]) -> tuple[MotionEntry, ...]:
    """The checked `motions` (or, in dataset.json / model.json, `sequences`) list, typed; an
    entry without `offset` (model.json) gets the running sum."""
    out, o = [], 0
    for x in items:
        out.append(MotionEntry(str(x["name"]), int(x["frames"]), int(x.get("offset", o))))
        o = out[-1].offset + out[-1].frames
    return tuple(out)


@dataclass(frozen=True, eq=False)
class Manifest(Mapping[str, Any]):
    """A manifest after its check, typed: each kind's subclass (ModelMeta, GraphMeta,
    CharacterMeta, RigMeta) is built once by its store from the checked JSON and trusted
    afterwards. `raw` is that JSON object, read-only, for the free-form fields (provenance,
    statistics); `meta["field"]` still reads it, as readers written before the typed fields do.
    """

    raw: Mapping[str, Any]

    def __getitem__(self, key: str) -> Any:
        return self.raw[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.raw)

    def __len__(self) -> int:
        return len(self.raw)

    @property
    def version(self) -> int:
        return int(self.raw["version"])


class CaptureFields(TypedDict):
    """The keyword arguments of the shared `CaptureManifest` fields (`capture_fields`)."""

    raw: Mapping[str, Any]
    fps: float
    up_axis: str
    units: str
    motions: tuple[MotionEntry, ...]
    num_vertices: int
    topology_hash: str


@dataclass(frozen=True, eq=False)
class CaptureManifest(Manifest):
    """The fields every artifact made from a dataset carries (model, character, rig): the
    capture's rate, up axis, units, motions and mesh identity."""

    fps: float
    up_axis: str
    units: str
    motions: tuple[MotionEntry, ...]
    num_vertices: int
    topology_hash: str

    @classmethod
    def capture_fields(cls, d: Mapping[str, Any], motions: str = "motions") -> CaptureFields:
        """The shared fields of the checked manifest `d` (its motion list under `motions`)."""
        return {"raw": MappingProxyType(dict(d)), "fps": float(d["fps"]),
                "up_axis": str(d.get("up_axis", "y")), "units": str(d.get("units", "m")),
                "motions": motion_entries(d[motions]), "num_vertices": int(d["num_vertices"]),
                "topology_hash": str(d["topology_hash"])}

    @property
    def motion_names(self) -> list[str]:
        return [m.name for m in self.motions]

    def frame_offsets(self) -> dict[str, int]:
        """First global frame of each motion (manifest order)."""
        return {m.name: m.offset for m in self.motions}

    @property
    def total_frames(self) -> int:
        return sum(m.frames for m in self.motions)


class CaptureFacade:
    """What a loaded model and a loaded character say about their capture, read from their
    typed manifest `meta` (one façade, not one per artifact)."""

    meta: CaptureManifest

    @property
    def motion_names(self) -> list[str]:
        return self.meta.motion_names

    @property
    def fps(self) -> float:
        return self.meta.fps

    @property
    def up_axis(self) -> str:
        return self.meta.up_axis

    @property
    def units(self) -> str:
        return self.meta.units

    @property
    def num_vertices(self) -> int:
        return self.meta.num_vertices

    @property
    def topology_hash(self) -> str:
        return self.meta.topology_hash

    def frame_offsets(self) -> dict[str, int]:
        """Global frame index of each motion's first frame."""
        return self.meta.frame_offsets()


# ------------------------------------------------------------------ arrays inside an artifact
#: largest array read from an artifact's .npy/.npz (a hostile header may declare petabytes)
MAX_ARRAY_BYTES = 8 << 30


def _header(fh: Any, where: Path, member: str = "") -> tuple[tuple[int, ...], np.dtype[Any]]:
    name = f"{where}[{member}]" if member else str(where)
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        else:
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    except (ValueError, OSError, EOFError, SyntaxError, TypeError) as e:
        raise FormatError(f"{name}: not a NumPy array ({e})") from e
    if dtype.hasobject:
        raise FormatError(f"{name}: holds Python objects (refused: loading them runs code)")
    return tuple(shape), dtype


def _check_size(shape: tuple[int, ...], dtype: np.dtype[Any], available: int, name: str,
                limit: float = MAX_ARRAY_BYTES) -> None:
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if nbytes > limit or nbytes > available:
        raise FormatError(f"{name}: declares a {shape} {dtype} array ({nbytes} bytes) but "
                          f"holds {available} bytes (truncated or corrupt)")


def load_npy(path: Path, *, mmap: bool = False) -> np.ndarray:
    """A .npy file of an artifact, its header checked against the file's size first (a lying
    header is a FormatError, not a petabyte allocation); never unpickles.
    Returns the array as stored, e.g. `(T, N, 3)` float32."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            shape, dtype = _header(fh, path)
            # memory-mapped arrays (a dataset's vertices) may exceed RAM: only the file bounds them
            _check_size(shape, dtype, size - fh.tell(), str(path),
                        math.inf if mmap else MAX_ARRAY_BYTES)
        return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except FormatError:
        raise
    except (OSError, ValueError, EOFError, MemoryError) as e:
        raise FormatError(f"{path}: unreadable ({type(e).__name__}: {e})") from e


def load_npz(path: Path, keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """Arrays of an artifact's .npz (`keys`, default all), every member's header checked
    against its stored size first; missing keys, truncation, a bad zip or pickled objects
    are a FormatError naming the file. Returns name -> array as stored
    (any shape, e.g. `(T, d)`)."""
    try:
        with zipfile.ZipFile(path) as zf:
            members = {n[:-4]: n for n in zf.namelist() if n.endswith(".npy")}
            wanted = list(members) if keys is None else list(keys)
            out = {}
            for k in wanted:
                if k not in members:
                    raise FormatError(f"{path}: no array {k!r}")
                info = zf.getinfo(members[k])
                with zf.open(info) as fh:
                    shape, dtype = _header(fh, path, k)
                    _check_size(shape, dtype, info.file_size, f"{path}[{k}]")
                with zf.open(info) as fh:
                    out[k] = np.lib.format.read_array(fh, allow_pickle=False)
            return out
    except FormatError:
        raise
    except (OSError, ValueError, EOFError, MemoryError, zipfile.BadZipFile,
            zipfile.LargeZipFile, NotImplementedError, KeyError, zlib.error) as e:
        # NotImplementedError: an unsupported zip compression method
        raise FormatError(f"{path}: unreadable ({type(e).__name__}: {e})") from e



def load_motion_arrays(path: Path, shapes: dict[str, tuple[int, ...]], what: str = "motion"
                       ) -> dict[str, np.ndarray]:
    """One finite float32 array per name from an artifact's .npz (latents, roots), each of the
    shape `shapes[name]`; anything else is a FormatError naming the file and the `what`."""
    out = {}
    for n, a in load_npz(path, list(shapes)).items():
        if a.dtype.kind not in "fiu":
            raise FormatError(f"{path}: {what} {n!r} has dtype {a.dtype}, expected float32")
        out[n] = a = a.astype(np.float32, copy=False)
        if a.shape != shapes[n]:
            raise FormatError(f"{path}: {what} {n!r} has shape {a.shape}, expected {shapes[n]}")
        if not np.isfinite(a).all():
            raise FormatError(f"{path}: {what} {n!r} holds NaN or infinite values")
    return out


def save_npz(path: str | Path | IO[bytes], arrays: Mapping[str, np.ndarray]) -> None:
    """Write `arrays` (name -> array, any shapes) to a path or an open binary file as the
    uncompressed .npz `load_npz` reads, never pickling. Unlike `np.savez(path, **arrays)`,
    every name is an array: a motion named `allow_pickle` would be taken there for the
    keyword and silently dropped. Shapes (e.g. `(T, d)`) are kept as given."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, a in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(a), allow_pickle=False)
