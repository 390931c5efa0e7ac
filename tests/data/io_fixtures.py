"""Helpers shared by the data I/O tests: small real slices (`real`, skipped without the real
captures) or synthetic ones (`mesh`, always there), files on disk, directory snapshots."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dynsurf.data.formats.obj import format_obj, obj_face_text
from tests.conftest import load_capture
from tests.synthetic import synthetic


def real(name: str = "samba", frames: int = 8, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    return load_capture(name, slice(start, start + frames))


def mesh(name: str = "samba", frames: int = 8, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Like `real`, from the synthetic stand-in of capture `name` (tests/synthetic.py)."""
    return synthetic(name, frames, start)


def write_obj_folder(folder: Path, v: np.ndarray, f: np.ndarray, stem: str = "mesh") -> list[Path]:
    """Per-frame OBJ files named without zero padding (mesh_0 .. mesh_12): order must be
    natural, not lexicographic."""
    folder.mkdir(parents=True, exist_ok=True)
    text = obj_face_text(f)
    paths = []
    for t in range(len(v)):
        p = folder / f"{stem}_{t}.obj"
        p.write_bytes(format_obj(v[t], f, text))
        paths.append(p)
    return paths


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under `root` with its bytes (for byte-identical checks)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def leftovers(parent: Path) -> list[str]:
    """Hidden temporary files/dirs an interrupted or refused write could leave behind."""
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))
