"""Synthetic mesh sequences made in the test: stand-ins for the real captures where a test
needs *a* moving closed-topology mesh, not the captured performance itself.

Each named sequence is a body-sized tube (its own vertex count and faces, so two names differ
in topology like two real captures do) that walks forward while bending and breathing: smooth
motion at a steady pace, no degenerate faces, no unreferenced vertices, so it passes
`dynsurf import`'s checks without a warning, like the captures it stands in for."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: what `tests.conftest.load_capture` and `synthetic_capture` both are
Loader = Callable[[str, "slice | None"], tuple[np.ndarray, np.ndarray]]

# name -> (rings, points per ring, frames, height m, radius m): the frame counts of the real
# captures (samba 175, pdance 201, chickenCrossing 400), smaller meshes
SPECS: dict[str, tuple[int, int, int, float, float]] = {
    "samba": (30, 32, 175, 1.78, 0.22),
    "pdance": (26, 28, 201, 1.9, 0.25),
    "chickenCrossing": (20, 24, 400, 2.9, 0.4),
    # a capture-sized mesh (10,000 vertices), for tests that need reading to take a while
    "dense": (100, 100, 200, 1.8, 0.25),
}


def tube_faces(rings: int, points: int) -> np.ndarray:
    """Triangles (F, 3) int32 of a tube of `rings` x `points` vertices, closed round."""
    r, p = np.meshgrid(np.arange(rings - 1), np.arange(points), indexing="ij")
    a = r * points + p
    b = r * points + (p + 1) % points
    c = a + points
    d = b + points
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                           np.stack([b, d, c], -1).reshape(-1, 3)]).astype(np.int32)


def synthetic_capture(name: str = "samba", frames: slice | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (T, N, 3) float32, faces (F, 3) int32), the signature of
    `tests.conftest.load_capture`."""
    rings, points, n_frames, height, radius = SPECS[name]
    t = np.arange(n_frames, dtype=np.float64)[:, None]  # (T, 1)
    h = np.repeat(np.linspace(0.0, 1.0, rings), points)[None, :]  # (1, N) 0 feet .. 1 head
    ang = np.tile(np.linspace(0.0, 2 * np.pi, points, endpoint=False), rings)[None, :]
    phase = 2 * np.pi * t / 40.0
    rad = radius * (0.6 + 0.4 * np.sin(np.pi * h)) * (1.0 + 0.05 * np.sin(phase + 3 * h))
    x = rad * np.cos(ang) + 0.15 * np.sin(phase) * h * h + 0.03 * t  # walks along x
    y = height * h + 0.02 * np.sin(2 * phase) * h
    z = rad * np.sin(ang) + 0.1 * np.cos(phase) * h
    v = np.stack([x, y, z], axis=-1)
    # cloth-like wobble, each vertex at its own period and phase: the sequence is not low rank
    rng = np.random.default_rng(rings * 1000 + points)
    period = rng.uniform(8.0, 60.0, (1, rings * points, 3))
    offset = rng.uniform(0.0, 2 * np.pi, (1, rings * points, 3))
    v += 0.004 * np.sin(2 * np.pi * t[:, :, None] / period + offset)
    v = v.astype(np.float32)
    if frames is not None:
        v = v[frames]
    return np.ascontiguousarray(v), tube_faces(rings, points)


def synthetic(name: str = "samba", frames: int = 8, start: int = 0
              ) -> tuple[np.ndarray, np.ndarray]:
    """`frames` frames of the synthetic sequence `name` from `start` (like io_fixtures.real)."""
    return synthetic_capture(name, slice(start, start + frames))


def real_and_synthetic() -> list[object]:
    """`@pytest.mark.parametrize("load", real_and_synthetic())`: a test taking a loader with
    `load_capture`'s signature runs on the real capture (skipped without it) and on its
    synthetic stand-in."""
    import pytest

    from tests.conftest import load_capture

    return [pytest.param(load_capture, id="real"), pytest.param(synthetic_capture, id="synthetic")]
