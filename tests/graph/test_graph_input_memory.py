"""A graph built from a model reads its frames decoded block by block (`DecodedFrames`): the
motion features of a model whose decoded motions are several times the features' working set
peak far below their size (traced allocations, numpy's included), and equal the features of
the fully decoded frames (docs/memory.md)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from dynsurf.codec.base import FitConfig, decode_chunked
from dynsurf.codec.decoded_frames import DecodedFrames
from dynsurf.data.centre import centre
from dynsurf.data.dataset import Dataset
from dynsurf.graph.build import GraphParams, motion_features_of, open_input
from dynsurf.graph.similarity import motion_features, select_vertices
from dynsurf.model.store import load_model
from dynsurf.model.train import train_model
from tests.synthetic import synthetic_capture

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def long_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A pca model of 4 motions x 2,000 frames of the 480-vertex stand-in (46 MB decoded)."""
    tmp = tmp_path_factory.mktemp("graph_memory")
    one, faces = synthetic_capture("chickenCrossing")
    with Dataset.build(tmp / "ds", faces, one.shape[1], fps=30.0) as ds:
        for k in range(4):
            v = np.concatenate([np.roll(one, 37 * k, axis=0)] * 5)
            c, r = centre(v)
            ds.append_motion(f"m{k}", c, r)
    return train_model(tmp / "ds", tmp / "model", codec_name="pca",
                       config=FitConfig(latent_dim=6, seed=0))


def test_model_features_are_read_in_blocks(long_model: Path) -> None:
    src = open_input(long_model)
    decoded = sum(src.frames) * src.num_vertices * 3 * 4
    params = GraphParams(vertices=32)
    tracemalloc.start()
    try:
        feats, k = motion_features_of(src, params)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # before: every motion decoded whole and listed at once (1x the decoded size, plus the
    # last motion's decode temporaries); now one block of frames plus the (6, F, K) features
    assert peak < 0.25 * decoded, f"peak {peak / 1e6:.1f} MB, decoded {decoded / 1e6:.1f} MB"
    model = load_model(long_model)
    vidx = select_vertices(src.num_vertices, 32, 0)
    want = motion_features([decode_chunked(model.codec, model.latents[m])
                            for m in src.motions], vidx)
    np.testing.assert_array_equal(feats, want)
    assert k == 32


def test_decoded_frames_index_like_the_decoded_array(long_model: Path) -> None:
    model = load_model(long_model)
    z = model.latents["m1"][:300]
    lazy = DecodedFrames(model.codec, z, block=7)
    full = decode_chunked(model.codec, z)
    assert lazy.shape == full.shape and len(lazy) == len(full) and lazy.ndim == 3
    for key in (slice(3, 200), slice(None, None, 5), 17, -1, np.array([4, 2, 299]),
                (slice(10, 20), np.array([0, 5])), (5, 3)):
        np.testing.assert_allclose(lazy[key], full[key], rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(lazy), full, rtol=0, atol=1e-6)
    with pytest.raises(IndexError):
        lazy[300]
