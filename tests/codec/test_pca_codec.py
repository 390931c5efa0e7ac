"""PCA codec: exactness at full rank, float16 storage, honest sizes."""

from __future__ import annotations

import numpy as np
import pytest

from dynsurf.codec.arrays import OVERHEAD_PER_ARRAY
from dynsurf.codec.base import FitConfig
from dynsurf.codec.pca import PCACodec
from dynsurf.errors import InputError
from tests.conftest import load_capture
from tests.synthetic import synthetic_capture


@pytest.fixture(scope="module", params=[pytest.param("real", marks=pytest.mark.slow), "synthetic"])
def frames(request):
    """40 frames of chickenCrossing: the real capture (skipped without it) or its stand-in."""
    load = load_capture if request.param == "real" else synthetic_capture
    v, f = load("chickenCrossing", slice(0, 40))
    return v - v.mean(axis=1, keepdims=True), f


def test_full_rank_reproduces_the_training_frames_exactly(frames):
    v, f = frames
    codec = PCACodec.fit(v, None, f, FitConfig(latent_dim=len(v) - 1,
                                               options={"dtype": "float32"}))
    rec = codec.decode(codec.encode(v))
    scale = np.abs(v).max()
    assert np.abs(rec - v).max() < 1e-5 * scale


def test_error_falls_with_more_components_and_float16_costs_little(frames):
    v, f = frames
    errs = {}
    for k in (2, 8, 20):
        c = PCACodec.fit(v, None, f, FitConfig(latent_dim=k))
        errs[k] = np.linalg.norm(c.decode(c.encode(v)) - v, axis=-1).mean()
    assert errs[2] > errs[8] > errs[20]
    c32 = PCACodec.fit(v, None, f, FitConfig(latent_dim=8, options={"dtype": "float32"}))
    e32 = np.linalg.norm(c32.decode(c32.encode(v)) - v, axis=-1).mean()
    assert abs(errs[8] - e32) < 0.01 * e32


def test_single_frame_shapes(frames):
    v, f = frames
    c = PCACodec.fit(v, None, f, FitConfig(latent_dim=5))
    z = c.encode(v[3])
    assert z.shape == (5,) and c.decode(z).shape == v[3].shape
    assert c.latent_dim == 5 and c.num_vertices == v.shape[1]


@pytest.mark.parametrize("dtype,bytes_per", [("float16", 2), ("float32", 4)])
def test_nbytes_matches_files_on_disk(frames, tmp_path, dtype, bytes_per):
    v, f = frames
    k = 6
    c = PCACodec.fit(v, None, f, FitConfig(latent_dim=k, options={"dtype": dtype}))
    n3 = v.shape[1] * 3
    assert c.nbytes() == n3 * 4 + k * n3 * bytes_per  # float32 mean + basis
    c.save(tmp_path)
    on_disk = (tmp_path / "decoder.npz").stat().st_size
    assert c.nbytes() <= on_disk <= c.nbytes() + 2 * OVERHEAD_PER_ARRAY
    back = PCACodec.load(tmp_path)
    np.testing.assert_array_equal(back.decode(c.encode(v[:3])), c.decode(c.encode(v[:3])))


def test_bad_latent_dim_and_option_are_clear_errors(frames):
    v, f = frames
    with pytest.raises(InputError, match="latent dim"):
        PCACodec.fit(v, None, f, FitConfig(latent_dim=len(v) + 1))
    with pytest.raises(InputError, match="unknown option"):
        PCACodec.fit(v, None, f, FitConfig(latent_dim=3, options={"colour": "red"}))


def test_all_three_solvers_agree(frames, monkeypatch):
    """Gram (F <= D), covariance (F > D) and truncated SVD (both large) give the same fit."""
    import dynsurf.codec.pca as pca

    v, f = frames
    few = v[:, :8]  # 40 frames of 8 vertices: 24 coordinates, so the covariance path
    cfg = FitConfig(latent_dim=5, options={"dtype": "float32"})

    def err(codec, x):
        return np.linalg.norm(codec.decode(codec.encode(x)) - x, axis=-1).mean()

    gram, cov = PCACodec.fit(v, None, f, cfg), PCACodec.fit(few, None, f, cfg)
    monkeypatch.setattr(pca, "_DENSE_LIMIT", 4)
    svd_big, svd_few = PCACodec.fit(v, None, f, cfg), PCACodec.fit(few, None, f, cfg)
    assert err(svd_big, v) == pytest.approx(err(gram, v), rel=1e-4)
    assert err(svd_few, few) == pytest.approx(err(cov, few), rel=1e-4)
    # same subspace: projecting one basis onto the other loses nothing
    b1, b2 = gram._basis.astype(np.float64), svd_big._basis.astype(np.float64)
    np.testing.assert_allclose(np.abs(b1 @ b2.T).max(axis=1), 1.0, atol=1e-3)
