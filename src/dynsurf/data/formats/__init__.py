"""Readers and writers of animated-mesh files, one module per format.

Library entry points (used by `dynsurf import`/`export` and by the render/export verbs):

* `read_sequence(path, template=None) -> (vertices (T, N, 3) float32, faces (F, 3) int32,
  frame_names)`; `read_raw` returns the full `RawSequence` (fps, up axis, per-frame files).
* `write_sequence(path, vertices, faces, fmt, fps=...)` writes one sequence atomically.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dynsurf.atomic import file_kind, prepare_output
from dynsurf.data.formats.base import Progress, RawSequence, no_progress
from dynsurf.data.formats.mesh_folder import (
    MESH_FOLDER_KIND,
    list_frames,
    read_mesh_folder,
    write_mesh_folder,
)
from dynsurf.data.formats.meshes import MESH_SUFFIXES, read_mesh, write_mesh_file
from dynsurf.data.formats.npz import probe_npz, read_npz, write_npz
from dynsurf.data.formats.pointcache import (
    probe_pointcache,
    read_mdd,
    read_pc2,
    write_mdd,
    write_pc2,
)
from dynsurf.data.formats.usd import USD_SUFFIXES, probe_usd, read_usd, write_usd
from dynsurf.errors import DynsurfError, InputError

__all__ = [
    "EXPORT_FORMATS", "RawSequence", "detect_format", "probe_frames", "read_raw",
    "read_sequence", "template_path",
    "write_sequence",
]

# export format -> suffix of what is written (obj/ply write a folder of per-frame files)
EXPORT_FORMATS = {"obj": ".obj", "ply": ".ply", "npz": ".npz", "pc2": ".pc2", "mdd": ".mdd",
                  "usd": ".usd"}

_Reader = Callable[..., RawSequence]


def _read_single_mesh(path: Path, template: Path | None = None,
                      progress: Progress = no_progress) -> RawSequence:
    v, f = read_mesh(path)
    progress(1)
    return RawSequence(v[None], f, path, [path.name], frame_files=[path])


READERS: dict[str, _Reader] = {
    "mesh_folder": read_mesh_folder,
    "mesh": _read_single_mesh,
    "npz": read_npz,
    "pc2": read_pc2,
    "mdd": read_mdd,
    "usd": read_usd,
}


def detect_format(path: str | Path) -> str:
    """Reader name for an input path (a folder of meshes, or a file by its suffix)."""
    path = Path(path)
    if path.is_dir():
        return "mesh_folder"
    if not path.exists():
        raise InputError("no such file or folder", path=path)
    s = path.suffix.lower()
    if s in MESH_SUFFIXES:
        return "mesh"
    if s == ".npz":
        return "npz"
    if s in (".pc2", ".mdd"):
        return s[1:]
    if s in USD_SUFFIXES:
        return "usd"
    raise InputError(
        "unknown input format: expected a folder of .obj/.ply meshes, .npz, .pc2 or .mdd "
        "(with --template), or .usd/.usda/.usdc", path=path)


def probe_frames(path: str | Path) -> int:
    """Cheap frame count of an input (for one progress bar over several inputs); 0 if unknown."""
    path = Path(path)
    try:
        fmt = detect_format(path)
        if fmt == "mesh_folder":
            return len(list_frames(path))
        if fmt == "npz":
            return probe_npz(path)
        if fmt in ("pc2", "mdd"):
            return probe_pointcache(path)
        if fmt == "usd":
            return probe_usd(path)
        return 1
    except (InputError, OSError, ValueError):
        return 0  # the real read reports the problem


def read_raw(path: str | Path, template: str | Path | None = None,
             progress: Progress = no_progress, *, workers: int | None = None) -> RawSequence:
    """Read one input sequence; `workers` processes read mesh folders (default: CPUs, <= 4)."""
    path = Path(path)
    fmt = detect_format(path)
    tpl = None if template is None else Path(template)
    if fmt == "mesh_folder":
        return read_mesh_folder(path, tpl, progress, workers=workers)
    return READERS[fmt](path, tpl, progress)


def read_sequence(path: str | Path, template: str | Path | None = None
                  ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(vertices (T, N, 3) float32 as captured, faces (F, 3) int32, frame names)."""
    raw = read_raw(path, template)
    return raw.vertices, raw.faces.astype(np.int32), raw.frame_names


def template_path(cache: str | Path) -> Path:
    """Where a point-cache export puts its template mesh: `walk.pc2` -> `walk.pc2.obj` (unique
    per cache, so a pc2 and an mdd of one stem, or an OBJ export beside them, never clash)."""
    cache = Path(cache)
    return cache.with_name(cache.name + ".obj")


def _staged(path: Path) -> Path:
    """A hidden sibling to write `path` under (same suffix: USD picks its encoding by it)."""
    return path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")


def check_targets(targets: list[Path], overwrite: bool, fmt: str) -> None:
    """Refuse, before anything is written, a target that exists (unless `overwrite`) or that
    is not a regular file (a folder is never replaced by a file): `atomic.prepare_output`."""
    for t in targets:
        prepare_output(t, overwrite=overwrite, kind=file_kind(f"{fmt} file"))


def write_sequence(path: str | Path, vertices: np.ndarray, faces: np.ndarray,
                   fmt: str | None = None, *, fps: float = 30.0, name: str | None = None,
                   frame_names: list[str] | None = None, up_axis: str = "y", units: str = "m",
                   template: bool = True, overwrite: bool = False,
                   progress: Progress = no_progress) -> list[Path]:
    """Write one sequence (positions as given) atomically; returns the paths written.

    `fmt` is one of EXPORT_FORMATS (default: from the suffix of `path`). obj/ply write a
    folder `path/` of `<name>_<frame>.<fmt>` files; pc2/mdd also write the first frame as the
    template mesh `template_path(path)` (`walk.pc2.obj`) unless `template=False`; usd writes
    `.usd` (binary crate), `.usda` (text) or `.usdc` by the suffix of `path`. Every target is
    checked before anything is written, and a cache and its template appear together or not
    at all."""
    path = Path(path)
    fmt = (fmt or path.suffix.lstrip(".")).lower()
    if fmt in ("usda", "usdc"):
        fmt = "usd"
    if fmt not in EXPORT_FORMATS:
        raise InputError(f"unknown export format {fmt!r} (one of: {', '.join(EXPORT_FORMATS)})")
    v = np.asarray(vertices, dtype=np.float32)
    if v.ndim != 3 or v.shape[2] != 3:
        raise InputError(f"vertices must be (T, N, 3), got {v.shape}")
    f = np.asarray(faces, dtype=np.int32)
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number, got {fps}")
    if frame_names is not None and len(frame_names) != len(v):
        raise InputError(f"{len(frame_names)} frame names for {len(v)} frames")
    name = name or path.stem or "mesh"
    if fmt in ("obj", "ply"):
        prepare_output(path, overwrite=overwrite, kind=MESH_FOLDER_KIND)  # before any work
        try:
            return write_mesh_folder(path, v, f, EXPORT_FORMATS[fmt], prefix=name,
                                     overwrite=overwrite, progress=progress)
        except DynsurfError:
            raise
        except OSError as e:
            raise InputError(f"cannot write ({e.strerror or e})", path=path) from None
    targets = [path]
    if fmt in ("pc2", "mdd") and template:
        targets.append(template_path(path))
    check_targets(targets, overwrite, fmt)
    staged = [_staged(t) for t in targets]
    try:
        if fmt == "npz":
            write_npz(staged[0], v, f, fps=fps, frame_names=frame_names)
        elif fmt == "pc2":
            write_pc2(staged[0], v, fps=fps)
        elif fmt == "mdd":
            write_mdd(staged[0], v, fps=fps)
        else:
            write_usd(staged[0], v, f, fps=fps, name=name, up_axis=up_axis, units=units)
        if len(targets) > 1:
            write_mesh_file(staged[1], v[0], f)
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
