"""Readers and writers of animated-mesh files, one module per format, and their registry.

Every format module declares its formats in a `FORMATS` tuple of `base.Format` (name,
suffixes, reader, writer, capabilities); `FORMATS` below lists the modules, and everything
here dispatches on those declarations only. Adding a format is one new module plus one line
in `FORMATS` (docs/formats.md, "Adding a format").

Library entry points (used by `dynsurf import`/`export` and by the render/export verbs):

* `read_sequence(path, template=None) -> (vertices (T, N, 3) float32, faces (F, 3) int32,
  frame_names)`; `read_raw` returns the full `RawSequence` (fps, up axis, per-frame files).
* `write_sequence(path, vertices, faces, fmt, fps=...)` writes one sequence atomically.
* `names(capability)`, `get_format(name)`, `input_help()`: what the registry holds, for
  help texts and checks.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from dynsurf.atomic import file_kind, prepare_output
from dynsurf.data.formats import mesh_folder, npz, pointcache, usd
from dynsurf.data.formats.base import (
    Capability,
    Format,
    Progress,
    RawSequence,
    ReadOptions,
    WriteOptions,
    no_progress,
)
from dynsurf.data.formats.meshes import write_mesh_file
from dynsurf.data.formats.pair import write_pair
from dynsurf.errors import DynsurfError, InputError
from dynsurf.values import CAPTURE_FPS

__all__ = [
    "FORMATS", "Format", "RawSequence", "detect_format", "export_suffixes", "get_format",
    "input_format", "input_help", "names", "probe_frames", "read_raw", "read_sequence",
    "template_path", "template_suffixes", "write_sequence",
]

#: every format, in the order help texts list them (one line per format module)
FORMATS: tuple[Format, ...] = (
    *mesh_folder.FORMATS,
    *npz.FORMATS,
    *pointcache.FORMATS,
    *usd.FORMATS,
)


def names(capability: Capability | None = None) -> list[str]:
    """Names of the formats that can `capability` ("read" or "write"; None: all)."""
    return [f.name for f in FORMATS if capability is None or f.can(capability)]


def get_format(name: str, capability: Capability = "write") -> Format:
    """The format called `name` (case-insensitive) that can `capability`, or one clear error
    listing the ones that can."""
    key = name.lower()
    for f in FORMATS:
        if f.name == key and f.can(capability):
            return f
    what = "export" if capability == "write" else "input"
    raise InputError(f"unknown {what} format {key!r} (one of: {', '.join(names(capability))})")


def input_help() -> str:
    """What `dynsurf import` reads, for help texts and errors ("a folder of .obj/.ply
    frames, .obj, ... or .usd/.usda/.usdc")."""
    labels = [f.label for f in FORMATS if f.can("read")]
    return ", ".join(labels[:-1]) + " or " + labels[-1] if len(labels) > 1 else labels[0]


def template_suffixes() -> tuple[str, ...]:
    """Suffixes of the inputs whose faces come from a template mesh (point caches)."""
    return tuple(s for f in FORMATS if f.needs_template and f.can("read") for s in f.suffixes)


def export_suffixes() -> tuple[str, ...]:
    """Every suffix an export may write (a cache's template mesh included), sorted."""
    out = {s for f in FORMATS if f.can("write") for s in f.suffixes}
    if any(f.needs_template and f.can("write") for f in FORMATS):
        out.add(_TEMPLATE_SUFFIX)
    return tuple(sorted(out))


def input_format(path: str | Path) -> Format:
    """The declaration of the format that reads an input path (a folder of meshes, or a file
    by its suffix), or one clear error."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file or folder", path=path)
    folder, s = path.is_dir(), path.suffix.lower()
    for f in FORMATS:
        if f.read is not None and f.reads_folder == folder and (folder or s in f.suffixes):
            return f
    raise InputError(f"unknown input format: expected {input_help()}", path=path)


def detect_format(path: str | Path) -> str:
    """Name of the format that reads an input path (`input_format(path).name`)."""
    return input_format(Path(path)).name


def probe_frames(path: str | Path) -> int:
    """Cheap frame count of an input (for one progress bar over several inputs); 0 if unknown."""
    path = Path(path)
    try:
        fmt = input_format(path)
        return fmt.probe(path) if fmt.probe is not None else 0
    except (InputError, OSError, ValueError):
        return 0  # the real read reports the problem


def read_raw(path: str | Path, template: str | Path | None = None,
             progress: Progress = no_progress, *, workers: int | None = None) -> RawSequence:
    """Read one input sequence (vertices `(T, N, 3)` float32, faces `(F, 3)`); `workers`
    processes read mesh folders (default: CPUs, <= 4)."""
    path = Path(path)
    fmt = input_format(path)
    assert fmt.read is not None  # input_format returns readers only
    tpl = None if template is None else Path(template)
    return fmt.read(path, ReadOptions(template=tpl, progress=progress, workers=workers))


def read_sequence(path: str | Path, template: str | Path | None = None
                  ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(vertices (T, N, 3) float32 as captured, faces (F, 3) int32, frame names)."""
    raw = read_raw(path, template)
    return raw.vertices, raw.faces.astype(np.int32), raw.frame_names


#: the template mesh written beside a point cache
_TEMPLATE_SUFFIX = ".obj"


def template_path(cache: str | Path) -> Path:
    """Where a point-cache export puts its template mesh: `walk.pc2` -> `walk.pc2.obj` (unique
    per cache, so a pc2 and an mdd of one stem, or an OBJ export beside them, never clash)."""
    cache = Path(cache)
    return cache.with_name(cache.name + _TEMPLATE_SUFFIX)


def _staged(path: Path) -> Path:
    """A hidden sibling to write `path` under (same suffix: USD picks its encoding by it)."""
    return path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")


def check_targets(targets: list[Path], overwrite: bool, fmt: str) -> None:
    """Refuse, before anything is written, a target that exists (unless `overwrite`) or that
    is not a regular file (a folder is never replaced by a file): `atomic.prepare_output`."""
    for t in targets:
        prepare_output(t, overwrite=overwrite, kind=file_kind(f"{fmt} file"))


def _output_format(key: str) -> Format:
    """The writer called `key`, else the writer of suffix `.key` (`usda` -> usd)."""
    key = key.lower()
    for f in FORMATS:
        if f.can("write") and f.name == key:
            return f
    for f in FORMATS:
        if f.can("write") and f".{key}" in f.suffixes:
            return f
    raise InputError(f"unknown export format {key!r} (one of: {', '.join(names('write'))})")


def write_sequence(path: str | Path, vertices: np.ndarray, faces: np.ndarray,
                   fmt: str | None = None, *, fps: float = 30.0, name: str | None = None,
                   frame_names: list[str] | None = None, up_axis: str = "y", units: str = "m",
                   template: bool = True, overwrite: bool = False,
                   progress: Progress = no_progress) -> list[Path]:
    """Write one sequence, vertices `(T, N, 3)` (positions as given) and faces `(F, 3)`,
    atomically; returns the paths written.

    `fmt` is one of `names("write")` (default: from the suffix of `path`). obj/ply write a
    folder `path/` of `<name>_<frame>.<fmt>` files; pc2/mdd also write the first frame as the
    template mesh `template_path(path)` (`walk.pc2.obj`) unless `template=False`; usd writes
    `.usd` (binary crate), `.usda` (text) or `.usdc` by the suffix of `path`. Every target is
    checked before anything is written, and a cache and its template appear together or not
    at all."""
    path = Path(path)
    form = _output_format(fmt or path.suffix.lstrip("."))
    v = np.asarray(vertices, dtype=np.float32)
    if v.ndim != 3 or v.shape[2] != 3:
        raise InputError(f"vertices must be (T, N, 3), got {v.shape}")
    f = np.asarray(faces, dtype=np.int32)
    fps = CAPTURE_FPS.check(fps, "fps")  # the rate the file will record
    if frame_names is not None and len(frame_names) != len(v):
        raise InputError(f"{len(frame_names)} frame names for {len(v)} frames")
    opts = WriteOptions(fps=fps, name=name or path.stem or "mesh", frame_names=frame_names,
                        up_axis=up_axis, units=units, overwrite=overwrite, progress=progress)
    if form.write_folder is not None:
        try:
            return form.write_folder(path, v, f, opts)
        except DynsurfError:
            raise
        except OSError as e:
            raise InputError(f"cannot write ({e.strerror or e})", path=path) from None
    assert form.write is not None  # _output_format returns writers only
    targets = [path]
    if form.needs_template and template:
        targets.append(template_path(path))
    check_targets(targets, overwrite, form.name)
    if len(targets) > 1:  # a cache and its template: old pair or new after any interruption
        write = form.write
        try:
            write_pair(targets[0], targets[1], lambda s: write(s, v, f, opts),
                       lambda s: write_mesh_file(s, v[0], f),
                       lambda: check_targets(targets, overwrite, form.name))
        except DynsurfError:
            raise
        except OSError as e:
            raise InputError(f"cannot write ({e.strerror or e})", path=path) from None
        progress(len(v))
        return targets
    staged = [_staged(t) for t in targets]
    try:
        form.write(staged[0], v, f, opts)
        for s, t in zip(staged, targets, strict=True):
            os.replace(s, t)
    except DynsurfError:
        raise
    except OSError as e:
        raise InputError(f"cannot write ({e.strerror or e})", path=path) from None
    finally:
        for s in staged:
            with contextlib.suppress(FileNotFoundError):
                s.unlink()
    progress(len(v))
    return targets
