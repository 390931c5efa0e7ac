"""PLY, one mesh per file, via trimesh with `process=False` (keeps the file's vertex order;
no merging, no reordering). Written as binary little-endian float32, so round trips are exact."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import trimesh

from dynsurf.errors import InputError


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (N, 3) float32 in file order, faces (F, 3) int64)."""
    path = Path(path)
    try:
        if path.stat().st_size == 0:
            raise InputError("empty file", path=path)
        mesh = trimesh.load(path, file_type="ply", process=False, force="mesh")
    except InputError:
        raise
    except OSError as e:
        raise InputError(f"unreadable ({e.strerror or e})", path=path) from None
    except Exception as e:  # trimesh raises many kinds on malformed files
        raise InputError(f"not a readable PLY mesh ({type(e).__name__}: {e})", path=path) from None
    v = np.asarray(mesh.vertices)
    if v.ndim != 2 or len(v) == 0:
        raise InputError("no vertices in PLY file", path=path)
    f = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    return np.ascontiguousarray(v, dtype=np.float32), f


def format_ply(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """Binary little-endian PLY: float32 x y z, uchar-counted int32 triangles."""
    v = np.ascontiguousarray(vertices, dtype="<f4")
    f = np.asarray(faces, dtype="<i4")
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment dynsurf\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    rec = np.empty(len(f), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    rec["n"] = 3
    rec["idx"] = f
    out = io.BytesIO()
    out.write(header)
    out.write(v.tobytes())
    out.write(rec.tobytes())
    return out.getvalue()
