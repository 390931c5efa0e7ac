"""Readers and writers of animated-mesh files, one module per format.

Library entry points (used by `dynsurf import`/`export` and by the render/export verbs):

* `read_sequence(path, template=None) -> (vertices (T, N, 3) float32, faces (F, 3) int32,
  frame_names)`; `read_raw` returns the full `RawSequence` (fps, up axis, per-frame files).
* `write_sequence(path, vertices, faces, fmt, fps=...)` writes one sequence atomically.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from dynsurf.atomic import file_kind, prepare_output
from dynsurf.data.formats.base import Progress, RawSequence, no_progress
from dynsurf.data.formats.mesh_folder import list_frames, read_mesh_folder, write_mesh_folder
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
from dynsurf.errors import InputError

__all__ = [
    "EXPORT_FORMATS", "RawSequence", "detect_format", "probe_frames", "read_raw",
    "read_sequence", "write_sequence",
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


def write_sequence(path: str | Path, vertices: np.ndarray, faces: np.ndarray,
                   fmt: str | None = None, *, fps: float = 30.0, name: str | None = None,
                   frame_names: list[str] | None = None, up_axis: str = "y", units: str = "m",
                   template: bool = True, overwrite: bool = False,
                   progress: Progress = no_progress) -> list[Path]:
    """Write one sequence (positions as given) atomically; returns the paths written.

    `fmt` is one of EXPORT_FORMATS (default: from the suffix of `path`). obj/ply write a
    folder `path/` of `<name>_<frame>.<fmt>` files; pc2/mdd also write the first frame as the
    template mesh `path` with suffix `.obj` unless `template=False`; usd writes `.usd`
    (binary crate), `.usda` (text) or `.usdc` by the suffix of `path`."""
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
    name = name or path.stem or "mesh"
    if fmt in ("obj", "ply"):
        return write_mesh_folder(path, v, f, EXPORT_FORMATS[fmt], prefix=name,
                                 overwrite=overwrite, progress=progress)
    targets = [path]
    if fmt in ("pc2", "mdd") and template:
        targets.append(path.with_suffix(".obj"))
    for t in targets:
        prepare_output(t, overwrite=overwrite, kind=file_kind(f"{fmt} file"))
    if fmt == "npz":
        write_npz(path, v, f, fps=fps, frame_names=frame_names)
    elif fmt == "pc2":
        write_pc2(path, v, fps=fps)
    elif fmt == "mdd":
        write_mdd(path, v, fps=fps)
    else:
        write_usd(path, v, f, fps=fps, name=name, up_axis=up_axis, units=units)
    if len(targets) > 1:
        write_mesh_file(targets[1], v[0], f)
    progress(len(v))
    return targets
