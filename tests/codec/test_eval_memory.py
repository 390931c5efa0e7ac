"""`dynsurf eval` on a long motion keeps it memory-mapped: the peak of traced allocations
(numpy's included; memory-mapped pages are not allocations) stays far below the motion's
size, and the farthest latent pairs are the exhaustive search's (docs/memory.md)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from dynsurf.codec.base import FitConfig
from dynsurf.data.centre import centre
from dynsurf.data.dataset import Dataset
from dynsurf.model.evaluate import evaluate, far_latent_pairs
from dynsurf.model.store import load_model
from dynsurf.model.train import train_model
from tests.synthetic import synthetic_capture

pytestmark = pytest.mark.slow

REPEATS = 20  # the 400-frame synthetic stand-in 20 times: 8,000 frames, 46 MB of float32


def _exhaustive(z: np.ndarray, count: int) -> list[tuple[int, int]]:
    """The greedy rule over the whole (T, T) matrix at once (small T only)."""
    z = np.asarray(z, np.float64)
    sq = (z * z).sum(axis=1)
    d = sq[:, None] + sq[None] - 2.0 * z @ z.T
    out: list[tuple[int, int]] = []
    for _ in range(min(count, len(z) // 2)):
        a, b = np.unravel_index(int(np.argmax(d)), d.shape)
        if d[a, b] <= 0:
            break
        out.append((int(a), int(b)))
        d[a, :] = d[:, a] = d[b, :] = d[:, b] = -1.0
    return out


def test_far_pairs_in_blocks_are_the_exhaustive_ones(monkeypatch) -> None:
    import dynsurf.model.evaluate as ev

    z = np.random.default_rng(5).normal(size=(301, 4)).astype(np.float32)
    monkeypatch.setattr(ev, "FAR_BLOCK_BYTES", 8 * 301 * 7)  # 7 rows a block: many blocks
    assert far_latent_pairs(z, 5) == _exhaustive(z, 5)
    assert far_latent_pairs(np.zeros((6, 3), np.float32)) == []  # no distance: no pair


def test_eval_of_a_long_motion_stays_memory_mapped(tmp_path: Path) -> None:
    one, faces = synthetic_capture("chickenCrossing")
    v = np.concatenate([one] * REPEATS)
    frames, n = v.shape[:2]
    with Dataset.build(tmp_path / "ds", faces, n, fps=30.0) as ds:
        c, r = centre(v)
        ds.append_motion("long", c, r)
    del v, c, r
    size = frames * n * 3 * 4
    out = train_model(tmp_path / "ds", tmp_path / "m", codec_name="pca",
                      config=FitConfig(latent_dim=6, seed=0))
    model, dataset = load_model(out), Dataset.open(tmp_path / "ds")
    dataset.motion("long")  # its one-off finiteness pass, not eval's
    import trimesh.triangles  # noqa: F401  (the Hausdorff distance's imports are no data)
    tracemalloc.start()
    try:
        report = evaluate(model, dataset, hausdorff_frames=2, interpolation_pairs=8)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # before: the (T, T) float64 latent distance matrix and two temporaries of its size
    # (3 x 512 MB); now blocks of frames and of distance rows
    assert peak < 0.5 * size, f"eval peak {peak / 1e6:.1f} MB for a {size / 1e6:.1f} MB motion"
    assert report["sequences"]["long"]["all"]["frames"] == frames
    assert report["interpolation"]["far_edge_deviation_pct"] is not None
