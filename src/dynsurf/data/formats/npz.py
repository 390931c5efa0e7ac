"""NumPy `.npz`: `vertices (T, N, 3)`, `faces (F, 3)`, optional `frame_names (T,)`, `fps`.

The layout of the captures in ../shared/data. Written uncompressed, so round trips are exact."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from dynsurf.atomic import atomic_file
from dynsurf.data.formats.base import Progress, RawSequence, default_frame_names, no_progress
from dynsurf.errors import InputError


def _open(path: Path) -> np.lib.npyio.NpzFile:
    try:
        if path.stat().st_size == 0:
            raise InputError("empty file", path=path)
        return np.load(path, allow_pickle=False)
    except InputError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise InputError(f"unreadable .npz ({e})", path=path) from None


def probe_npz(path: Path) -> int:
    """Frame count without reading the vertices (reads the .npy header only)."""
    with _open(path) as z:
        if "vertices" not in z.files:
            return 0
        with z.zip.open("vertices.npy") as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape = np.lib.format.read_array_header_1_0(fh)[0]
            else:
                shape = np.lib.format.read_array_header_2_0(fh)[0]
        return int(shape[0]) if shape else 0


def read_npz(path: Path, template: Path | None = None, progress: Progress = no_progress
             ) -> RawSequence:
    path = Path(path)
    with _open(path) as z:
        missing = [k for k in ("vertices", "faces") if k not in z.files]
        if missing:
            raise InputError(
                f"missing array(s) {', '.join(missing)} (has: {', '.join(z.files) or 'none'}); "
                "expected vertices (T, N, 3) and faces (F, 3)",
                path=path,
            )
        try:
            v = z["vertices"]
            f = z["faces"]
            names = [str(s) for s in z["frame_names"]] if "frame_names" in z.files else None
            fps = float(z["fps"]) if "fps" in z.files else None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
            raise InputError(f"unreadable .npz ({e})", path=path) from None
    if v.ndim != 3 or v.shape[2] != 3:
        raise InputError(f"vertices must be (T, N, 3), got {v.shape}", path=path)
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"faces must be (F, 3) triangles, got {f.shape}", path=path)
    if not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"faces must be integers, got {f.dtype}", path=path)
    if names is not None and len(names) != len(v):
        names = None
    progress(len(v))
    return RawSequence(
        vertices=np.ascontiguousarray(v, dtype=np.float32),
        faces=f.astype(np.int64),
        source=path,
        frame_names=names or default_frame_names(len(v)),
        fps=fps,
    )


def write_npz(path: Path, vertices: np.ndarray, faces: np.ndarray, *, fps: float = 30.0,
              frame_names: list[str] | None = None) -> None:
    names = np.asarray(frame_names or default_frame_names(len(vertices)))
    with atomic_file(path, "wb") as fh:
        np.savez(
            fh,
            vertices=np.ascontiguousarray(vertices, dtype=np.float32),
            faces=np.asarray(faces, dtype=np.int32),
            frame_names=names,
            fps=np.float64(fps),
        )
